//! The planner's per-tick rules ([`Node`]): each encoder tick once, in order → the reference of
//! that tick; the encoder's deadline supervised in real time.

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::msg::{EncoderSample, ReferenceSample, RunControl, service_state};
use polyknee_common::node::{Node, NodeReport, Wake};
use polyknee_common::profile::Profile;
use polyknee_common::timing::{self, InputClock};
use polyknee_common::topics;
use polyknee_common::validate::ConfigError;

use crate::core::PlannerCore;

/// The longest a reader's wait lasts before it looks at its run control again, ns.
const REPORT_WAIT_NS: u64 = 100_000_000;

/// The planner service's node: [`PlannerCore`] behind the encoder's tick.
#[derive(Debug, Clone)]
pub struct PlannerNode {
    core: PlannerCore,
    period_ns: u64,
    clock: InputClock,
    lockstep: bool,
    last_tick: Option<u64>,
    out: VecDeque<ReferenceSample>,
}

impl PlannerNode {
    /// The planner of `profile`.
    pub fn new(profile: &Profile) -> Result<Self, ConfigError> {
        let period_ns = profile.run.period_ns();
        Ok(Self {
            core: PlannerCore::new(profile)?,
            period_ns,
            clock: InputClock::new(&topics::ENCODER, Duration::from_nanos(period_ns)),
            lockstep: true,
            last_tick: None,
            out: VecDeque::new(),
        })
    }
}

impl Node for PlannerNode {
    type Input = EncoderSample;
    type Output = ReferenceSample;

    fn handle_start(&mut self, start: &RunControl, now_ns: u64) {
        self.lockstep = start.lockstep == 1;
        let start_fig_ns = timing::start_of(start);
        if self.lockstep {
            self.clock.start(start_fig_ns);
        } else {
            // the encoder's first sample is due a period after the start
            self.clock
                .arm(start_fig_ns, now_ns.max(start.start_ns + self.period_ns));
        }
    }

    fn handle_input(&mut self, s: EncoderSample, now_ns: u64) {
        self.clock.on_sample(s.header.stamp_ns, now_ns);
        let tick = s.header.tick;
        if self.last_tick.is_some_and(|t| tick <= t) {
            return;
        }
        self.last_tick = Some(tick);
        self.out.push_back(self.core.reference(tick));
    }

    fn handle_timeout(&mut self, now_ns: u64) {
        if !self.lockstep {
            self.clock.check(now_ns);
        }
    }

    fn handle_stop(&mut self, _now_ns: u64) {}

    fn poll_output(&mut self) -> Option<ReferenceSample> {
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Wake {
        let deadline_ns = self.clock.deadline_ns();
        Wake::Input {
            expected_ns: None,
            within_ns: deadline_ns.max(REPORT_WAIT_NS),
        }
    }

    fn report(&self) -> NodeReport {
        let inputs = [self.clock.health(), Default::default()];
        NodeReport {
            tick: self.last_tick.unwrap_or(0),
            state: service_state::RUNNING,
            inputs,
            deadline_misses: timing::misses_of(&inputs),
            faults: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::Header;

    fn enc(tick: u64) -> EncoderSample {
        EncoderSample {
            header: Header {
                tick,
                ..Header::default()
            },
            ..EncoderSample::default()
        }
    }

    fn lockstep_start() -> RunControl {
        RunControl {
            lockstep: 1,
            ..RunControl::default()
        }
    }

    #[test]
    fn each_encoder_tick_gives_its_reference_once_in_order() {
        let mut n = PlannerNode::new(&Profile::default()).expect("default profile");
        n.handle_start(&lockstep_start(), 0);
        for t in [0, 1, 1, 0, 3] {
            n.handle_input(enc(t), 0);
        }
        let ticks: Vec<u64> = std::iter::from_fn(|| n.poll_output())
            .map(|r| r.header.tick)
            .collect();
        assert_eq!(ticks, vec![0, 1, 3]);
        assert_eq!(n.report().tick, 3);
    }

    #[test]
    fn real_time_counts_a_silent_encoder_as_missed_deadlines() {
        let mut n = PlannerNode::new(&Profile::default()).expect("default profile");
        let period = Profile::default().run.period_ns();
        let start = RunControl {
            lockstep: 0,
            start_ns: 1_000_000_000,
            ..RunControl::default()
        };
        n.handle_start(&start, start.start_ns);
        n.handle_timeout(start.start_ns + 100 * period);
        assert!(n.report().deadline_misses > 0, "{:?}", n.report());
        // lockstep never checks a deadline
        let mut l = PlannerNode::new(&Profile::default()).expect("default profile");
        l.handle_start(&lockstep_start(), 0);
        l.handle_timeout(u64::MAX / 2);
        assert_eq!(l.report().deadline_misses, 0);
    }
}
