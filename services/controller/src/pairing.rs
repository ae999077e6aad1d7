//! The controller's inputs: encoder sample and reference paired by tick, their deadlines and
//! the stale hold. No I/O, no clock: times are arguments (ns of CLOCK_MONOTONIC).
//!
//! The shell hands every sample it takes to [`Pairing::on_encoder`] / [`Pairing::on_reference`]
//! with the time it took it, then asks [`Pairing::poll`] once per wake-up what to do:
//! - [`Decision::Step`]: the newest encoder sample, not handled yet, and the reference of the
//!   same tick (a step supersedes a stale hold due in the same wake-up: the motor gets the
//!   fresh command; its own watchdog held it meanwhile, which the ride-through models);
//! - [`Decision::Hold`] (armed, real time only): no step for a whole deadline since the last
//!   one (or since the first sample was due, or since the last stale hold): hold, once per
//!   deadline.
//!
//! Each input's [`InputClock`] counts one miss per deadline that passed without a sample,
//! whether the late sample or the check noticed it first; the controller's
//! `deadline_misses` is their sum.

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::msg::{EncoderSample, ReferenceSample};
use polyknee_common::timing::{InputClock, InputHealth};
use polyknee_common::topics;

/// References kept while waiting for the encoder sample of their tick.
pub const MAX_QUEUED_REFERENCES: usize = 64;

/// What the controller does in this wake-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Run the control law on this pair (same tick).
    Step(EncoderSample, ReferenceSample),
    /// Inputs silent for a deadline: publish a stale hold stamped with this tick.
    Hold(u64),
}

/// Pairing by tick and deadline watch of `polyknee/encoder` and `polyknee/reference`.
#[derive(Debug, Clone)]
pub struct Pairing {
    enc_clock: InputClock,
    ref_clock: InputClock,
    latest_enc: Option<EncoderSample>,
    refs: VecDeque<ReferenceSample>,
    last_done: Option<u64>,
    deadline_ns: u64,
    /// Start of the current deadline of the step (armed only): the last step, the first due
    /// time or the last stale hold.
    hold_from_ns: Option<u64>,
    /// Stale holds decided.
    pub stale_holds: u64,
}

impl Pairing {
    /// The inputs of a controller running with `control_period`.
    pub fn new(control_period: Duration) -> Self {
        let deadline = topics::ENCODER.deadline(control_period);
        Self {
            enc_clock: InputClock::new(&topics::ENCODER, control_period),
            ref_clock: InputClock::new(&topics::REFERENCE, control_period),
            latest_enc: None,
            refs: VecDeque::new(),
            last_done: None,
            deadline_ns: deadline.as_nanos().min(u128::from(u64::MAX)) as u64,
            hold_from_ns: None,
            stale_holds: 0,
        }
    }

    /// START at `start_ns` without deadlines (lockstep).
    pub fn start(&mut self, start_ns: u64) {
        self.enc_clock.start(start_ns);
        self.ref_clock.start(start_ns);
    }

    /// START at `start_ns`, deadlines supervised (real time); the first samples are due at
    /// `first_due_ns`.
    pub fn arm(&mut self, start_ns: u64, first_due_ns: u64) {
        self.enc_clock.arm(start_ns, first_due_ns);
        self.ref_clock.arm(start_ns, first_due_ns);
        self.hold_from_ns = Some(first_due_ns);
    }

    /// An encoder sample taken at `now_ns` (the newest one replaces any older not handled).
    pub fn on_encoder(&mut self, s: EncoderSample, now_ns: u64) {
        self.enc_clock.on_sample(s.header.stamp_ns, now_ns);
        self.latest_enc = Some(s);
    }

    /// A reference taken at `now_ns`, queued until the encoder sample of its tick.
    pub fn on_reference(&mut self, r: ReferenceSample, now_ns: u64) {
        self.ref_clock.on_sample(r.header.stamp_ns, now_ns);
        self.refs.push_back(r);
        if self.refs.len() > MAX_QUEUED_REFERENCES {
            self.refs.pop_front();
        }
    }

    /// What to do at `now_ns`, after the wake-up's samples were handed in (see the module).
    pub fn poll(&mut self, now_ns: u64) -> Option<Decision> {
        if self.hold_from_ns.is_some() {
            self.enc_clock.check(now_ns);
            self.ref_clock.check(now_ns);
        }
        if let Some(pair) = self.next_pair() {
            if self.hold_from_ns.is_some() {
                self.hold_from_ns = Some(now_ns);
            }
            return Some(Decision::Step(pair.0, pair.1));
        }
        let from = self.hold_from_ns?;
        if now_ns.saturating_sub(from) <= self.deadline_ns {
            return None;
        }
        self.hold_from_ns = Some(now_ns);
        self.stale_holds += 1;
        Some(Decision::Hold(self.last_done.map_or(0, |t| t + 1)))
    }

    /// The newest encoder sample, if not handled yet, with the reference of its tick (the
    /// references up to that tick leave the queue).
    fn next_pair(&mut self) -> Option<(EncoderSample, ReferenceSample)> {
        let enc = self.latest_enc?;
        let tick = enc.header.tick;
        if self.last_done.is_some_and(|t| tick <= t) {
            return None;
        }
        let r = self.refs.iter().find(|r| r.header.tick == tick).copied()?;
        // references come in tick order: the ones up to this tick are at the front
        while self.refs.front().is_some_and(|r| r.header.tick <= tick) {
            self.refs.pop_front();
        }
        if self.refs.iter().any(|r| r.header.tick <= tick) {
            self.refs.retain(|r| r.header.tick > tick);
        }
        self.last_done = Some(tick);
        Some((enc, r))
    }

    /// The tick of the last step (`None` before any).
    pub fn last_done(&self) -> Option<u64> {
        self.last_done
    }

    /// Deadlines missed on both inputs so far.
    pub fn deadline_misses(&self) -> u64 {
        u64::from(self.enc_clock.misses()) + u64::from(self.ref_clock.misses())
    }

    /// The inputs' timing for the heartbeat: encoder, reference.
    pub fn health(&self) -> [InputHealth; 2] {
        [self.enc_clock.health(), self.ref_clock.health()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::Header;

    const MS: u64 = 1_000_000;

    fn header(tick: u64, stamp_ns: u64) -> Header {
        Header {
            tick,
            stamp_ns,
            ..Header::default()
        }
    }

    fn enc(tick: u64, stamp_ns: u64) -> EncoderSample {
        EncoderSample {
            header: header(tick, stamp_ns),
            ..EncoderSample::default()
        }
    }

    fn reference(tick: u64, stamp_ns: u64) -> ReferenceSample {
        ReferenceSample {
            header: header(tick, stamp_ns),
            ..ReferenceSample::default()
        }
    }

    /// Real time at 500 Hz (deadline 6 ms), START at 0, first samples due at 2 ms.
    fn armed() -> Pairing {
        let mut p = Pairing::new(Duration::from_millis(2));
        p.arm(0, 2 * MS);
        p
    }

    /// Tick `k` of the encoder and the planner, both taken at `t`; the decision at `t`.
    fn tick(p: &mut Pairing, k: u64, t: u64) -> Option<Decision> {
        p.on_encoder(enc(k, t - 20_000), t);
        p.on_reference(reference(k, t - 10_000), t);
        p.poll(t)
    }

    fn stepped(d: Option<Decision>) -> Option<u64> {
        match d {
            Some(Decision::Step(e, r)) => {
                assert_eq!(e.header.tick, r.header.tick);
                Some(e.header.tick)
            }
            _ => None,
        }
    }

    #[test]
    fn samples_pair_by_tick_whatever_order_they_come_in() {
        let mut p = Pairing::new(Duration::from_millis(2));
        p.start(0);
        // reference first, then the encoder sample of the same tick
        p.on_reference(reference(1, 10), 20);
        assert_eq!(p.poll(30), None);
        p.on_encoder(enc(1, 40), 50);
        assert_eq!(stepped(p.poll(60)), Some(1));
        assert_eq!(p.poll(70), None, "a tick is handled once");
        // the encoder ahead: waits for its reference; an older reference is skipped
        p.on_encoder(enc(3, 80), 90);
        p.on_reference(reference(2, 85), 95);
        assert_eq!(p.poll(100), None);
        p.on_reference(reference(3, 105), 110);
        assert_eq!(stepped(p.poll(120)), Some(3));
        // a late reference of a handled tick never steps again
        p.on_reference(reference(2, 125), 130);
        assert_eq!(p.poll(140), None);
        assert_eq!(p.last_done(), Some(3));
        // unarmed (lockstep): no hold, no miss, however long the silence
        assert_eq!(p.poll(10_000 * MS), None);
        assert_eq!((p.deadline_misses(), p.stale_holds), (0, 0));
    }

    #[test]
    fn the_reference_queue_is_bounded() {
        let mut p = Pairing::new(Duration::from_millis(2));
        for k in 0..(MAX_QUEUED_REFERENCES as u64 + 10) {
            p.on_reference(reference(k, k), k);
        }
        // the oldest were dropped: tick 0 cannot pair any more, tick 10 can
        p.on_encoder(enc(0, 1), 1);
        assert_eq!(p.poll(2), None);
        p.on_encoder(enc(10, 3), 3);
        assert_eq!(stepped(p.poll(4)), Some(10));
    }

    #[test]
    fn silent_inputs_hold_once_per_deadline_and_a_fresh_pair_steps_again() {
        let mut p = armed();
        let mut t = 2 * MS;
        for k in 1..=5 {
            assert_eq!(stepped(tick(&mut p, k, t)), Some(k));
            t += 2 * MS;
        }
        let last = t - 2 * MS;
        // silent: a hold after the 6 ms deadline, the next one a deadline later
        let mut holds = Vec::new();
        while t <= last + 30 * MS {
            if let Some(Decision::Hold(k)) = p.poll(t) {
                assert_eq!(k, 6, "the hold is stamped with the next tick");
                holds.push(t - last);
            }
            t += MS;
        }
        assert_eq!(holds, vec![7 * MS, 14 * MS, 21 * MS, 28 * MS]);
        assert_eq!(p.stale_holds, 4);
        // one miss per deadline on each input: 30 ms of silence → 4 each
        assert_eq!(p.deadline_misses(), 8);
        let [e, r] = p.health();
        assert_eq!((e.misses, r.misses), (4, 4));
        assert!(e.slack_min_us < 0 && r.slack_min_us < 0);
        // the encoder comes back at tick 21: stepped at once, no hold
        assert_eq!(stepped(tick(&mut p, 21, t)), Some(21));
        assert_eq!(p.poll(t + 5 * MS), None);
    }

    #[test]
    fn a_silent_planner_alone_holds_too() {
        let mut p = armed();
        assert_eq!(stepped(tick(&mut p, 1, 2 * MS)), Some(1));
        let mut held = None;
        for k in 2..=6u64 {
            let t = 2 * MS * k;
            p.on_encoder(enc(k, t), t);
            if let Some(Decision::Hold(h)) = p.poll(t) {
                held = Some((t, h));
                break;
            }
        }
        // the deadline ended at 8 ms; the wake-up at 10 ms holds for tick 2
        assert_eq!(held, Some((10 * MS, 2)));
        let [e, r] = p.health();
        assert_eq!((e.misses, r.misses), (0, 1));
    }

    #[test]
    fn a_late_pair_is_one_miss_whichever_comes_first_the_check_or_the_samples() {
        // the last pair at 10 ms; the wake-up at 16.5 ms brings tick 5 and the check
        let wake = 16 * MS + MS / 2;
        let setup = || {
            let mut p = armed();
            for (k, t) in [(1, 2 * MS), (2, 4 * MS), (3, 6 * MS), (4, 10 * MS)] {
                assert_eq!(stepped(tick(&mut p, k, t)), Some(k));
            }
            p
        };
        // samples taken first, then the decision
        let mut a = setup();
        a.on_encoder(enc(5, 12 * MS), wake);
        a.on_reference(reference(5, 12 * MS), wake + 1_000);
        assert_eq!(
            stepped(a.poll(wake + 2_000)),
            Some(5),
            "the fresh pair supersedes the hold"
        );
        // the check first (nothing there yet: hold), then the samples in the same wake-up
        let mut b = setup();
        assert_eq!(b.poll(wake), Some(Decision::Hold(5)));
        b.on_encoder(enc(5, 12 * MS), wake + 1_000);
        b.on_reference(reference(5, 12 * MS), wake + 2_000);
        assert_eq!(stepped(b.poll(wake + 3_000)), Some(5));
        for p in [&a, &b] {
            let [e, r] = p.health();
            assert_eq!((e.misses, r.misses), (1, 1));
            assert!(e.slack_min_us < 0 && r.slack_min_us < 0);
        }
        // exactly on the deadline: in time
        let mut c = setup();
        c.on_encoder(enc(5, 15 * MS), 16 * MS);
        c.on_reference(reference(5, 15 * MS), 16 * MS);
        assert_eq!(stepped(c.poll(16 * MS)), Some(5));
        assert_eq!(c.deadline_misses(), 0);
        assert_eq!(c.health()[0].slack_min_us, 0);
    }

    #[test]
    fn the_first_samples_are_due_from_start() {
        let mut p = Pairing::new(Duration::from_millis(2));
        p.arm(100 * MS, 102 * MS);
        // published before START: not counted (but still paired: the data is good)
        p.on_encoder(enc(0, 99 * MS), 101 * MS);
        assert_eq!(p.health()[0].samples, 0);
        assert_eq!(p.poll(108 * MS), None, "the first deadline ends at 108 ms");
        assert_eq!(p.poll(108 * MS + 1), Some(Decision::Hold(0)));
        assert_eq!(p.deadline_misses(), 2);
    }
}
