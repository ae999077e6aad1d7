//! Per-topic timing of one subscriber (DESIGN §5): sample age, deadline slack and misses.
//!
//! Each service keeps one [`InputClock`] per subscribed topic and reports its [`InputHealth`] in
//! its heartbeat (`polyknee/health`), so the supervisor, the recorder and `polyknee top` see, per
//! topic and per reader: how old the samples were when taken (publish stamp → receive), how close
//! the gap between two samples came to the topic's deadline, and how many deadlines passed
//! without a sample. Times are arguments (ns of CLOCK_MONOTONIC): the type does no I/O.
//!
//! In lockstep, time is simulated and the deadline is never checked; ages are still wall-clock
//! transport figures.

use std::time::Duration;

use iceoryx2::prelude::*;

use crate::topics::Topic;

/// Names of the topics an [`InputHealth::topic`] index refers to (index 0: unused slot).
pub const TOPIC_NAMES: [&str; 7] = [
    "",
    crate::topics::ENCODER.name,
    crate::topics::REFERENCE.name,
    crate::topics::MOTOR_COMMAND.name,
    crate::topics::MOTOR_STATE.name,
    crate::topics::PLANT_STATE.name,
    crate::topics::CONTROLLER_STATUS.name,
];

/// The service that publishes data topic `name`, for messages ("polyknee-encoder").
pub fn publisher_of(name: &str) -> &'static str {
    use crate::topics as t;
    match name {
        n if n == t::ENCODER.name => "polyknee-encoder",
        n if n == t::REFERENCE.name => "polyknee-planner",
        n if n == t::MOTOR_COMMAND.name || n == t::CONTROLLER_STATUS.name => "polyknee-controller",
        n if n == t::MOTOR_STATE.name => "polyknee-motor",
        n if n == t::PLANT_STATE.name => "polyknee-plant-sim",
        _ => "its publisher",
    }
}

/// Index of `name` in [`TOPIC_NAMES`] (0 when it is not a data topic).
pub fn topic_index(name: &str) -> u32 {
    TOPIC_NAMES
        .iter()
        .position(|n| *n == name)
        .map_or(0, |i| i as u32)
}

/// Timing figures of one subscribed topic, as carried in the heartbeat.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("polyknee::InputHealth/v1")]
pub struct InputHealth {
    /// Index into [`TOPIC_NAMES`]; 0 marks an unused slot.
    pub topic: u32,
    /// Deadlines that passed without a sample (one per deadline elapsed).
    pub misses: u32,
    /// Samples taken.
    pub samples: u64,
    /// Deadline of the topic, µs.
    pub deadline_us: u32,
    /// Age of the newest sample when it was taken (publish stamp → receive), µs.
    pub age_last_us: u32,
    /// Largest such age so far, µs.
    pub age_max_us: u32,
    /// Smallest deadline slack so far: deadline − gap between two samples, µs (negative: the
    /// deadline was missed by that much). `i32::MAX` until two samples arrived.
    pub slack_min_us: i32,
}

/// Age, slack and deadline bookkeeping of one subscribed topic.
#[derive(Debug, Clone)]
pub struct InputClock {
    deadline_ns: u64,
    last_rx_ns: Option<u64>,
    /// Start of the current silent interval (last sample, or the last miss counted).
    armed_ns: Option<u64>,
    /// Start of the current silence (last sample, or the arming), for the log.
    silent_from_ns: Option<u64>,
    /// The silence already reported, s (reports at 1, 2, 4, … s).
    reported_s: u64,
    health: InputHealth,
}

/// The first silence of an input that is logged, s (then at 2, 4, 8, … s).
pub const SILENCE_REPORT_S: u64 = 1;

fn us(ns: u64) -> u32 {
    (ns / 1000).min(u64::from(u32::MAX)) as u32
}

impl InputClock {
    /// Timing of `topic` for a control period of `control_period`.
    pub fn new<T>(topic: &Topic<T>, control_period: Duration) -> Self {
        let deadline = topic.deadline(control_period);
        Self::with_deadline(topic.name, deadline)
    }

    /// Timing of the topic called `name` with an explicit deadline.
    pub fn with_deadline(name: &str, deadline: Duration) -> Self {
        let deadline_ns = deadline.as_nanos().min(u128::from(u64::MAX)) as u64;
        Self {
            deadline_ns,
            last_rx_ns: None,
            armed_ns: None,
            silent_from_ns: None,
            reported_s: 0,
            health: InputHealth {
                topic: topic_index(name),
                deadline_us: us(deadline_ns),
                slack_min_us: i32::MAX,
                ..InputHealth::default()
            },
        }
    }

    /// Starts the deadline at `now_ns` (the run's start), before the first sample.
    pub fn arm(&mut self, now_ns: u64) {
        self.armed_ns = Some(now_ns);
        self.silent_from_ns = Some(now_ns);
    }

    /// The longest silence logged in the current silent interval, s (0: none).
    pub fn silence_reported_s(&self) -> u64 {
        self.reported_s
    }

    /// The topic's name.
    pub fn topic_name(&self) -> &'static str {
        TOPIC_NAMES
            .get(self.health.topic as usize)
            .copied()
            .unwrap_or("?")
    }

    /// A sample published at `stamp_ns` was taken at `now_ns`.
    pub fn on_sample(&mut self, stamp_ns: u64, now_ns: u64) {
        let h = &mut self.health;
        let age = now_ns.saturating_sub(stamp_ns);
        h.samples += 1;
        h.age_last_us = us(age);
        h.age_max_us = h.age_max_us.max(h.age_last_us);
        if let Some(prev) = self.last_rx_ns {
            let gap = now_ns.saturating_sub(prev) as i128;
            let slack_us = (self.deadline_ns as i128 - gap) / 1000;
            let slack = slack_us.clamp(i128::from(i32::MIN), i128::from(i32::MAX)) as i32;
            h.slack_min_us = h.slack_min_us.min(slack);
        }
        self.last_rx_ns = Some(now_ns);
        self.armed_ns = Some(now_ns);
        if self.reported_s > 0 {
            let silent_s = self
                .silent_from_ns
                .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
            tracing::info!(
                "`{}`: samples again after {silent_s:.1} s of silence",
                self.topic_name()
            );
        }
        self.silent_from_ns = Some(now_ns);
        self.reported_s = 0;
    }

    /// True (and one miss counted) when a whole deadline has passed at `now_ns` since the last
    /// sample or the last miss; false before [`InputClock::arm`] or the first sample.
    /// A silence of 1, 2, 4, … s is logged once each, naming the topic and its publisher's
    /// usual service, so that a service left without a peer says what it waits for.
    pub fn check(&mut self, now_ns: u64) -> bool {
        if let Some(t) = self.silent_from_ns {
            let silent_s = now_ns.saturating_sub(t) / 1_000_000_000;
            let next = (self.reported_s * 2).max(SILENCE_REPORT_S);
            if silent_s >= next {
                self.reported_s = silent_s;
                tracing::warn!(
                    "no sample on `{}` for {silent_s} s (deadline {:.1} ms): waiting for {}",
                    self.topic_name(),
                    self.deadline_ns as f64 * 1e-6,
                    publisher_of(self.topic_name())
                );
            }
        }
        match self.armed_ns {
            Some(t) if now_ns.saturating_sub(t) > self.deadline_ns => {
                self.health.misses = self.health.misses.saturating_add(1);
                self.armed_ns = Some(now_ns);
                true
            }
            _ => false,
        }
    }

    /// Whether the newest sample is younger than the deadline at `now_ns` (false before any).
    pub fn fresh(&self, now_ns: u64) -> bool {
        self.last_rx_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.deadline_ns)
    }

    /// The deadline, ns.
    pub fn deadline_ns(&self) -> u64 {
        self.deadline_ns
    }

    /// The figures for the heartbeat.
    pub fn health(&self) -> InputHealth {
        self.health
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn age_slack_and_misses_follow_the_samples() {
        let mut c =
            InputClock::with_deadline(crate::topics::ENCODER.name, Duration::from_millis(6));
        assert_eq!(c.health().topic, 1);
        assert!(!c.check(100 * MS), "no deadline before arming or a sample");
        c.on_sample(10 * MS, 10 * MS + 30_000);
        c.on_sample(12 * MS, 12 * MS + 50_000);
        let h = c.health();
        assert_eq!((h.samples, h.age_last_us, h.age_max_us), (2, 50, 50));
        // gap 2.02 ms against a 6 ms deadline
        assert_eq!(h.slack_min_us, 3980);
        assert!(!c.check(17 * MS), "5 ms after the last sample: in time");
        assert!(c.fresh(17 * MS));
        assert!(c.check(19 * MS), "7 ms: missed");
        assert!(!c.check(20 * MS), "one miss per deadline");
        assert!(c.check(26 * MS));
        assert!(!c.fresh(26 * MS));
        c.on_sample(30 * MS, 30 * MS);
        let h = c.health();
        assert_eq!(h.misses, 2);
        // the gap 12.05 → 30 ms overran the deadline by ~12 ms
        assert_eq!(h.slack_min_us, -11_950);
    }

    #[test]
    fn armed_clock_misses_without_any_sample() {
        let mut c = InputClock::with_deadline("polyknee/motor/command", Duration::from_millis(6));
        c.arm(0);
        assert!(c.check(7 * MS));
        assert_eq!(c.health().misses, 1);
        assert_eq!(c.health().slack_min_us, i32::MAX);
        assert_eq!(topic_index("nope"), 0);
    }

    #[test]
    fn a_silent_input_is_reported_at_1_2_4_s_and_cleared_by_a_sample() {
        let mut c = InputClock::new(&crate::topics::ENCODER, Duration::from_millis(2));
        assert_eq!(c.topic_name(), crate::topics::ENCODER.name);
        assert_eq!(publisher_of(c.topic_name()), "polyknee-encoder");
        c.arm(0);
        let s = 1_000_000_000;
        c.check(s / 2);
        assert_eq!(c.silence_reported_s(), 0);
        c.check(s + 1);
        assert_eq!(c.silence_reported_s(), 1);
        c.check(s + s / 2);
        assert_eq!(c.silence_reported_s(), 1, "not again before 2 s");
        c.check(2 * s);
        assert_eq!(c.silence_reported_s(), 2);
        c.check(3 * s);
        assert_eq!(c.silence_reported_s(), 2, "next at 4 s");
        c.check(4 * s);
        assert_eq!(c.silence_reported_s(), 4);
        c.on_sample(4 * s, 4 * s);
        assert_eq!(c.silence_reported_s(), 0);
        c.check(4 * s + s / 2);
        assert_eq!(c.silence_reported_s(), 0);
    }
}
