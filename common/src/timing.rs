//! Per-topic timing of one subscriber (docs/PERFORMANCE.md, timing contract): sample age, deadline slack and misses.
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

#[cfg(feature = "zero-copy")]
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
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::InputHealth/v1")
)]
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
///
/// The contract, in the reader's time (ns of CLOCK_MONOTONIC when a sample is taken or the
/// deadline checked):
/// - [`InputClock::start`] (or [`InputClock::arm`]) sets START: samples published before it
///   waited for the run and are left out of every figure.
/// - Only an armed clock ([`InputClock::arm`], real time) has deadlines: the first one ends one
///   deadline after the first sample is due, each later one one deadline after the last sample
///   taken, or after the previous deadline missed. A deadline that passed without a sample is
///   one miss, counted by whichever comes first, the sample taken late or a check after the
///   deadline: the count depends on the times alone, not on their order in a wake-up.
/// - A sample taken exactly on the deadline is in time (slack 0).
/// - The slack (deadline − gap, the first gap measured from the due time of the first sample)
///   is negative exactly when a miss was counted: a miss also lowers the slack to what the
///   silence reached when it was counted.
///
/// An unarmed clock (lockstep, a reader without a deadline) reports samples and ages only.
#[derive(Debug, Clone)]
pub struct InputClock {
    deadline_ns: u64,
    /// START: samples published before it are not counted, ns.
    start_ns: Option<u64>,
    /// Deadlines supervised (armed).
    armed: bool,
    last_rx_ns: Option<u64>,
    /// Start of the current deadline: the last sample, the due time of the first one, or the
    /// end of the last deadline counted as missed.
    due_from_ns: Option<u64>,
    /// Start of the current gap for the slack: the last sample or the due time of the first.
    gap_from_ns: Option<u64>,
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

/// `deadline − gap`, µs, rounded down (a gap 1 ns over the deadline is −1 µs, never 0).
fn slack_us(deadline_ns: u64, gap_ns: u64) -> i32 {
    let d = i128::from(deadline_ns) - i128::from(gap_ns);
    d.div_euclid(1000)
        .clamp(i128::from(i32::MIN), i128::from(i32::MAX)) as i32
}

/// START for the figures of a run started by `start`: tick 0's time in real time
/// (`start_ns`), the START message's own stamp in lockstep (whose ticks are not on the clock).
pub fn start_of(start: &crate::msg::RunControl) -> u64 {
    if start.lockstep == 1 {
        start.header.stamp_ns
    } else {
        start.start_ns
    }
}

/// Deadline misses over a set of inputs (a service's [`InputHealth`] list): what its readers
/// counted, the figure the run summary adds up.
pub fn misses_of(inputs: &[InputHealth]) -> u64 {
    inputs
        .iter()
        .filter(|i| i.topic != 0)
        .map(|i| u64::from(i.misses))
        .sum()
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
            start_ns: None,
            armed: false,
            last_rx_ns: None,
            due_from_ns: None,
            gap_from_ns: None,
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

    /// Sets START (`start_ns`, the run's start time): samples published before it are left out
    /// of the figures. No deadlines (lockstep, a reader without one): see [`InputClock::arm`].
    pub fn start(&mut self, start_ns: u64) {
        self.start_ns = Some(start_ns);
    }

    /// Sets START and supervises the deadline (real time): the first sample is due at
    /// `first_due_ns` (ns), and missed when none was taken a deadline after that.
    pub fn arm(&mut self, start_ns: u64, first_due_ns: u64) {
        self.start(start_ns);
        self.armed = true;
        self.due_from_ns = Some(first_due_ns);
        self.gap_from_ns = Some(first_due_ns);
        self.silent_from_ns = Some(first_due_ns);
    }

    /// Whether the deadline is supervised ([`InputClock::arm`]).
    pub fn armed(&self) -> bool {
        self.armed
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

    /// Counts the deadlines that ended before `now_ns` without a sample; returns how many.
    fn settle(&mut self, now_ns: u64) -> u32 {
        let (true, Some(from)) = (self.armed, self.due_from_ns) else {
            return 0;
        };
        let d = self.deadline_ns.max(1);
        let silent = now_ns.saturating_sub(from);
        if silent <= d {
            return 0;
        }
        // deadlines ending at from + k·d < now, k ≥ 1
        let n = (silent - 1) / d;
        self.due_from_ns = Some(from.saturating_add(n.saturating_mul(d)));
        let n = u32::try_from(n).unwrap_or(u32::MAX);
        let h = &mut self.health;
        h.misses = h.misses.saturating_add(n);
        let gap = now_ns.saturating_sub(self.gap_from_ns.unwrap_or(from));
        h.slack_min_us = h.slack_min_us.min(slack_us(self.deadline_ns, gap));
        n
    }

    /// A sample published at `stamp_ns` was taken at `now_ns`. The deadlines that ended
    /// without a sample before this one are counted now (unless a check counted them already).
    /// A sample published before START is not counted.
    pub fn on_sample(&mut self, stamp_ns: u64, now_ns: u64) {
        if self.start_ns.is_some_and(|s| stamp_ns < s) {
            return;
        }
        self.settle(now_ns);
        let h = &mut self.health;
        let age = now_ns.saturating_sub(stamp_ns);
        h.samples += 1;
        h.age_last_us = us(age);
        h.age_max_us = h.age_max_us.max(h.age_last_us);
        if self.armed
            && let Some(from) = self.gap_from_ns
        {
            let gap = now_ns.saturating_sub(from);
            h.slack_min_us = h.slack_min_us.min(slack_us(self.deadline_ns, gap));
        }
        self.last_rx_ns = Some(now_ns);
        if self.armed {
            self.due_from_ns = Some(now_ns);
            self.gap_from_ns = Some(now_ns);
        }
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

    /// The deadlines that ended without a sample before `now_ns`, counted now (0 when a
    /// sample or an earlier check already covered them, and always 0 unarmed).
    /// A silence of 1, 2, 4, … s is logged once each, naming the topic and its publisher's
    /// usual service, so that a service left without a peer says what it waits for.
    pub fn check(&mut self, now_ns: u64) -> u32 {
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
        self.settle(now_ns)
    }

    /// Whether the newest sample is younger than the deadline at `now_ns` (false before any).
    pub fn fresh(&self, now_ns: u64) -> bool {
        self.last_rx_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.deadline_ns)
    }

    /// When the newest counted sample was taken, ns (`None` before any).
    pub fn last_sample_ns(&self) -> Option<u64> {
        self.last_rx_ns
    }

    /// The deadline, ns.
    pub fn deadline_ns(&self) -> u64 {
        self.deadline_ns
    }

    /// Deadlines missed so far.
    pub fn misses(&self) -> u32 {
        self.health.misses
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

    /// Takes a sample published at `stamp_ns` at `now_ns`; returns the misses it counted.
    fn sample(c: &mut InputClock, stamp_ns: u64, now_ns: u64) -> u32 {
        let before = c.misses();
        c.on_sample(stamp_ns, now_ns);
        c.misses() - before
    }

    /// An armed clock of `polyknee/encoder` with a 6 ms deadline, START at 0, first due at 2 ms.
    fn armed() -> InputClock {
        let mut c =
            InputClock::with_deadline(crate::topics::ENCODER.name, Duration::from_millis(6));
        c.arm(0, 2 * MS);
        c
    }

    #[test]
    fn an_unarmed_clock_reports_samples_and_ages_but_no_deadline_figures() {
        let mut c =
            InputClock::with_deadline(crate::topics::ENCODER.name, Duration::from_millis(6));
        assert_eq!(c.health().topic, 1);
        assert_eq!(c.check(100 * MS), 0, "no deadline unarmed");
        c.on_sample(10 * MS, 10 * MS + 30_000);
        c.on_sample(12 * MS, 12 * MS + 50_000);
        // a gap of 20 ms: lockstep's wall-clock pauses are no misses
        assert_eq!(sample(&mut c, 32 * MS, 32 * MS + 50_000), 0);
        assert_eq!(c.check(60 * MS), 0);
        let h = c.health();
        assert_eq!((h.samples, h.age_last_us, h.age_max_us), (3, 50, 50));
        assert_eq!((h.misses, h.slack_min_us), (0, i32::MAX));
        assert!(c.fresh(32 * MS) && !c.fresh(40 * MS));
    }

    #[test]
    fn age_slack_and_misses_follow_the_samples() {
        let mut c = armed();
        c.on_sample(3 * MS, 3 * MS + 30_000);
        c.on_sample(5 * MS, 5 * MS + 50_000);
        let h = c.health();
        assert_eq!((h.samples, h.age_last_us, h.age_max_us), (2, 50, 50));
        // the first gap from the due time (1.03 ms), the second 2.02 ms, against 6 ms
        assert_eq!(h.slack_min_us, 3980);
        assert_eq!(
            c.check(11 * MS),
            0,
            "5.95 ms after the last sample: in time"
        );
        assert!(c.fresh(11 * MS));
        assert_eq!(c.check(12 * MS), 1, "7 ms: missed");
        assert_eq!(c.check(13 * MS), 0, "one miss per deadline");
        assert_eq!(
            c.check(17 * MS + 50_000),
            0,
            "the next deadline ends at 17.05 ms"
        );
        assert_eq!(c.check(18 * MS), 1);
        assert!(!c.fresh(18 * MS));
        // 25 ms: a third deadline ended at 23.05 ms; the sample counts it
        assert_eq!(sample(&mut c, 25 * MS, 25 * MS), 1);
        let h = c.health();
        assert_eq!(h.misses, 3);
        // the gap 5.05 → 25 ms overran the deadline by 13.95 ms
        assert_eq!(h.slack_min_us, -13_950);
    }

    #[test]
    fn a_late_sample_counts_the_same_whether_taken_before_or_after_the_check() {
        // last sample at 10 ms; the wake-up at 16.5 ms brings a sample and a check
        let wake = 16 * MS + MS / 2;
        let mut sample_first = armed();
        sample_first.on_sample(5 * MS, 5 * MS);
        sample_first.on_sample(10 * MS, 10 * MS);
        assert_eq!(
            sample(&mut sample_first, wake - 100_000, wake),
            1,
            "late: missed"
        );
        assert_eq!(sample_first.check(wake + 10_000), 0);
        let mut check_first = armed();
        check_first.on_sample(5 * MS, 5 * MS);
        check_first.on_sample(10 * MS, 10 * MS);
        assert_eq!(check_first.check(wake), 1);
        assert_eq!(sample(&mut check_first, wake - 100_000, wake + 10_000), 0);
        for c in [&sample_first, &check_first] {
            let h = c.health();
            assert_eq!(h.misses, 1);
            assert!(h.slack_min_us < 0, "{h:?}");
        }
        // the negative slack is what the silence reached: −0.5 ms and −0.51 ms
        assert_eq!(sample_first.health().slack_min_us, -500);
        assert_eq!(check_first.health().slack_min_us, -510);
    }

    #[test]
    fn a_sample_exactly_on_the_deadline_is_in_time_and_one_ns_later_is_a_miss() {
        let mut c = armed();
        c.on_sample(2 * MS, 2 * MS);
        assert_eq!(c.check(8 * MS), 0);
        assert_eq!(sample(&mut c, 8 * MS, 8 * MS), 0, "gap = deadline");
        assert_eq!(c.health().slack_min_us, 0);
        assert_eq!(
            sample(&mut c, 14 * MS + 1, 14 * MS + 1),
            1,
            "gap = deadline + 1 ns"
        );
        let h = c.health();
        assert_eq!((h.misses, h.slack_min_us), (1, -1));
    }

    #[test]
    fn the_figures_start_at_start() {
        // a sample published before START waited for the run: not counted, not fresh
        let mut c2 =
            InputClock::with_deadline(crate::topics::ENCODER.name, Duration::from_millis(6));
        c2.arm(20 * MS, 22 * MS);
        assert_eq!(sample(&mut c2, 15 * MS, 21 * MS), 0);
        assert_eq!(c2.health().samples, 0);
        assert!(!c2.fresh(21 * MS));
        // the first deadline runs from the first due time, not from the stale sample
        assert_eq!(c2.check(28 * MS), 0);
        assert_eq!(c2.check(28 * MS + 1), 1);
        c2.on_sample(29 * MS, 29 * MS);
        assert_eq!(c2.health().samples, 1);
        // the first gap is measured from the due time: 7 ms against 6 ms
        assert_eq!(c2.health().slack_min_us, -1000);
        // unarmed with START: the same gate, no deadlines
        let mut c3 =
            InputClock::with_deadline(crate::topics::ENCODER.name, Duration::from_millis(6));
        c3.start(20 * MS);
        c3.on_sample(19 * MS, 21 * MS);
        c3.on_sample(20 * MS, 21 * MS);
        assert_eq!(c3.health().samples, 1);
    }

    #[test]
    fn an_armed_clock_misses_without_any_sample_one_per_deadline() {
        let mut c = InputClock::with_deadline("polyknee/motor/command", Duration::from_millis(6));
        c.arm(0, 0);
        assert_eq!(c.check(7 * MS), 1);
        assert_eq!(c.health().misses, 1);
        assert!(c.health().slack_min_us < 0);
        // a reader stalled for 100 ms counts every deadline that ended meanwhile
        assert_eq!(c.check(107 * MS), 16);
        assert_eq!(c.misses(), 17);
        assert_eq!(topic_index("nope"), 0);
        assert_eq!(misses_of(&[c.health(), InputHealth::default()]), 17);
    }

    proptest::proptest! {
        /// Negative slack ⇔ a counted miss, whatever the times and the order of samples and
        /// checks; and the count depends on the sample times only.
        #[test]
        fn negative_slack_is_a_miss_and_the_count_ignores_the_checks(
            steps in proptest::collection::vec((0u64..15 * MS, proptest::bool::ANY), 1..60)
        ) {
            let mut with_checks = armed();
            let mut samples_only = armed();
            let mut t = 2 * MS;
            for (dt, is_sample) in steps {
                t += dt;
                if is_sample {
                    with_checks.on_sample(t, t);
                    samples_only.on_sample(t, t);
                } else {
                    with_checks.check(t);
                }
                let h = with_checks.health();
                proptest::prop_assert_eq!(h.misses > 0, h.slack_min_us < 0, "{:?}", h);
            }
            with_checks.check(t);
            samples_only.check(t);
            proptest::prop_assert_eq!(with_checks.misses(), samples_only.misses());
        }
    }

    #[test]
    fn a_silent_input_is_reported_at_1_2_4_s_and_cleared_by_a_sample() {
        let mut c = InputClock::new(&crate::topics::ENCODER, Duration::from_millis(2));
        assert_eq!(c.topic_name(), crate::topics::ENCODER.name);
        assert_eq!(publisher_of(c.topic_name()), "polyknee-encoder");
        c.arm(0, 0);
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
