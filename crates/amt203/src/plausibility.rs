//! Plausibility filter for absolute encoder positions, the one every encoder path uses. The
//! AMT203 has no checksum (CUI AMT20 datasheet), so a corrupted byte reads as a valid position: a step
//! larger than the shaft can physically turn in the elapsed sample periods is rejected and
//! counted. The filter works at any resolution (the AMT203's 4096 counts, or the finer
//! model-level encoder of a simulation profile).

use std::fmt;

use super::codec::{COUNTS_PER_TURN, Counts};

/// Rejects position steps larger than possible in the elapsed sample periods.
///
/// The limit grows with the periods since the last accepted sample (`max · periods`), so after
/// a real fast move during a run of rejected or missed samples the filter catches up instead
/// of rejecting forever. The first sample (or the first after [`Plausibility::reset`]) is
/// always accepted. Steps are taken the short way round the wrap of `counts_per_turn`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plausibility {
    max_step_counts_per_sample: u32,
    counts_per_turn: u32,
    last: Option<u32>,
    periods_since_accept: u32,
    rejected: u64,
}

/// A position step the filter rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Implausible {
    /// The step from the last accepted position, counts (signed, short way round).
    pub step_counts: i32,
    /// The largest step allowed for the elapsed periods, counts.
    pub allowed_counts: u32,
    /// Sample periods since the last accepted position.
    pub periods: u32,
    /// Counts per turn of the encoder judged.
    pub counts_per_turn: u32,
}

impl fmt::Display for Implausible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "encoder position jumped {} counts ({:.1} deg) in {} sample period(s), more than the \
             {} counts the shaft can turn: rejected as a glitch (the AMT203 has no checksum); \
             check the SPI wiring and shielding, or raise encoder.max_speed_deg_s",
            self.step_counts,
            f64::from(self.step_counts) * 360.0 / f64::from(self.counts_per_turn.max(1)),
            self.periods,
            self.allowed_counts
        )
    }
}

impl std::error::Error for Implausible {}

/// Inputs to [`Plausibility::from_speed`] that give no usable limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlausibilityLimitError {
    /// The speed given, deg/s.
    pub max_speed_deg_per_s: f64,
    /// The sample period given, s.
    pub period_s: f64,
    /// The resolution given, counts per turn.
    pub counts_per_turn: u32,
}

impl fmt::Display for PlausibilityLimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "plausibility limit from {} deg/s over {} s at {} counts per turn is not a finite \
             positive step below half a turn: use a positive speed and period whose product is \
             below 180 deg, and at least 4 counts per turn",
            self.max_speed_deg_per_s, self.period_s, self.counts_per_turn
        )
    }
}

impl std::error::Error for PlausibilityLimitError {}

impl Plausibility {
    /// A filter for the AMT203 (4096 counts per turn) allowing `max_step_counts_per_sample`
    /// counts per sample period (at least 1, at most 2047: beyond half a turn any reading would
    /// pass).
    pub fn new(max_step_counts_per_sample: u16) -> Self {
        Self::with_resolution(
            u32::from(max_step_counts_per_sample),
            u32::from(COUNTS_PER_TURN),
        )
    }

    /// A filter for an encoder of `counts_per_turn` (at least 4) allowing
    /// `max_step_counts_per_sample` counts per sample period (1 to half a turn − 1).
    pub fn with_resolution(max_step_counts_per_sample: u32, counts_per_turn: u32) -> Self {
        let counts_per_turn = counts_per_turn.max(4);
        Self {
            max_step_counts_per_sample: max_step_counts_per_sample
                .clamp(1, counts_per_turn / 2 - 1),
            counts_per_turn,
            last: None,
            periods_since_accept: 0,
            rejected: 0,
        }
    }

    /// The AMT203's limit from the fastest physical shaft speed, deg/s, and the sample
    /// period, s: see [`Plausibility::from_speed_and_resolution`] at 4096 counts per turn.
    /// E.g. 8000 rpm (the AMT203's own limit, 48 000 deg/s) at 2 ms gives 1094 counts; a knee
    /// linkage at 720 deg/s gives 18.
    pub fn from_speed(
        max_speed_deg_per_s: f64,
        period_s: f64,
    ) -> Result<Self, PlausibilityLimitError> {
        Self::from_speed_and_resolution(max_speed_deg_per_s, period_s, u32::from(COUNTS_PER_TURN))
    }

    /// The limit from the fastest physical shaft speed, deg/s, the sample period, s, and the
    /// resolution: `ceil(speed · period / (360° / counts_per_turn)) + 1` counts (the +1 covers
    /// quantisation: two readings of a motion of n counts can differ by n + 1).
    pub fn from_speed_and_resolution(
        max_speed_deg_per_s: f64,
        period_s: f64,
        counts_per_turn: u32,
    ) -> Result<Self, PlausibilityLimitError> {
        let err = PlausibilityLimitError {
            max_speed_deg_per_s,
            period_s,
            counts_per_turn,
        };
        let cpt = f64::from(counts_per_turn);
        let counts = (max_speed_deg_per_s * period_s / 360.0 * cpt).ceil() + 1.0;
        let ok = max_speed_deg_per_s > 0.0
            && period_s > 0.0
            && counts_per_turn >= 4
            && counts.is_finite();
        if !ok || counts >= cpt / 2.0 {
            return Err(err);
        }
        Ok(Self::with_resolution(counts as u32, counts_per_turn))
    }

    /// The limit, counts per sample period.
    pub fn max_step_counts_per_sample(&self) -> u32 {
        self.max_step_counts_per_sample
    }

    /// Checks one AMT203 sample (call once per sample period). `Ok` passes the position
    /// through and makes it the new reference; `Err` rejects it, counts it and keeps the old
    /// reference.
    pub fn check(&mut self, counts: Counts) -> Result<Counts, Implausible> {
        self.judge(u32::from(counts.get()))?;
        self.accept(u32::from(counts.get()));
        Ok(counts)
    }

    /// Judges one raw reading (call once per sample period with a reading) without making it
    /// the reference: `Err` rejects and counts it. A caller that then finds the reading usable
    /// calls [`Plausibility::accept`]; one that does not (e.g. outside the linkage's range)
    /// leaves the old reference, and the limit keeps widening.
    pub fn judge(&mut self, raw_counts: u32) -> Result<(), Implausible> {
        self.periods_since_accept = self.periods_since_accept.saturating_add(1);
        let Some(last) = self.last else {
            return Ok(());
        };
        let periods = self.periods_since_accept;
        let allowed = self.max_step_counts_per_sample.saturating_mul(periods);
        let step = self.step(raw_counts, last);
        if step.unsigned_abs() <= allowed {
            return Ok(());
        }
        self.rejected += 1;
        Err(Implausible {
            step_counts: step,
            allowed_counts: allowed,
            periods,
            counts_per_turn: self.counts_per_turn,
        })
    }

    /// Makes `raw_counts` the reference of the next judgement.
    pub fn accept(&mut self, raw_counts: u32) {
        self.last = Some(raw_counts % self.counts_per_turn);
        self.periods_since_accept = 0;
    }

    /// A sample period passed without a reading (bus or protocol error): widens the next limit.
    pub fn missed(&mut self) {
        self.missed_periods(1);
    }

    /// `periods` sample periods passed without a reading (e.g. a sampling clock that skipped
    /// ticks after an overrun): widens the next limit by as many steps.
    pub fn missed_periods(&mut self, periods: u64) {
        let n = u32::try_from(periods).unwrap_or(u32::MAX);
        self.periods_since_accept = self.periods_since_accept.saturating_add(n);
    }

    /// Forgets the reference: the next sample is accepted as is (e.g. after a power cycle).
    pub fn reset(&mut self) {
        self.last = None;
        self.periods_since_accept = 0;
    }

    /// Samples rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The last accepted position, raw counts.
    pub fn last(&self) -> Option<u32> {
        self.last
    }

    /// The step from `prev` to `counts` the short way round, counts.
    fn step(&self, counts: u32, prev: u32) -> i32 {
        let cpt = i64::from(self.counts_per_turn);
        let mut d = (i64::from(counts) - i64::from(prev)).rem_euclid(cpt);
        if d >= cpt / 2 {
            d -= cpt;
        }
        d as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_from_speed_and_period() {
        // 48 000 deg/s · 2 ms = 96 deg = 1092.27 counts → 1093 + 1
        let p = Plausibility::from_speed(48_000.0, 0.002).unwrap();
        assert_eq!(p.max_step_counts_per_sample(), 1094);
        let p = Plausibility::from_speed(720.0, 0.002).unwrap();
        assert_eq!(p.max_step_counts_per_sample(), 18); // 16.38 → 17 + 1
        assert!(Plausibility::from_speed(f64::NAN, 0.002).is_err());
        assert!(Plausibility::from_speed(100.0, 0.0).is_err());
        assert!(Plausibility::from_speed(100_000.0, 0.002).is_err()); // 200 deg per sample
    }

    #[test]
    fn a_spike_is_rejected_and_counted() {
        let mut p = Plausibility::new(18);
        assert_eq!(p.check(Counts(1000)), Ok(Counts(1000)));
        let e = p.check(Counts(3000)).unwrap_err();
        assert_eq!(e.step_counts, 2000);
        assert_eq!(e.allowed_counts, 18);
        assert_eq!(p.rejected(), 1);
        assert!(e.to_string().contains("rejected as a glitch"), "{e}");
        // the reference stays: the next ordinary sample passes
        assert_eq!(p.check(Counts(1010)), Ok(Counts(1010)));
        assert_eq!(p.rejected(), 1);
        assert_eq!(p.last(), Some(1010));
    }

    #[test]
    fn a_legal_motion_passes_across_the_wrap() {
        let mut p = Plausibility::from_speed(720.0, 0.002).unwrap();
        // 720 deg/s for 2 s at 2 ms: 1440 deg, through the 4096 wrap four times
        let mut deg = 350.0;
        for _ in 0..1000 {
            let c = Counts::from_deg(deg).unwrap();
            assert_eq!(p.check(c), Ok(c), "at {deg} deg");
            deg += 720.0 * 0.002;
        }
        assert_eq!(p.rejected(), 0);
    }

    #[test]
    fn the_limit_widens_over_missed_samples() {
        let mut p = Plausibility::new(10);
        assert!(p.check(Counts(0)).is_ok());
        assert!(p.check(Counts(25)).is_err()); // 25 > 10 · 1
        p.missed(); // three periods since the last accepted sample
        assert_eq!(p.check(Counts(25)), Ok(Counts(25))); // 25 ≤ 10 · 3
        p.reset();
        assert_eq!(p.check(Counts(2000)), Ok(Counts(2000)));
    }

    #[test]
    fn any_resolution_and_judge_without_accepting() {
        // 720 deg/s at 2 ms at 20 bits: 1.44 deg = 4194.3 counts → 4195 + 1
        let mut p = Plausibility::from_speed_and_resolution(720.0, 0.002, 1 << 20).unwrap();
        assert_eq!(p.max_step_counts_per_sample(), 4196);
        assert_eq!(p.judge(1_000), Ok(()));
        p.accept(1_000);
        // across the wrap: 1000 → 2^20 − 3000 is a step of −4000
        assert_eq!(p.judge((1 << 20) - 3000), Ok(()));
        // judged but not accepted: the reference stays at 1000, two periods now
        let e = p.judge(1_000 + 9_000).unwrap_err();
        assert_eq!(
            (e.step_counts, e.allowed_counts, e.periods),
            (9_000, 4196 * 2, 2)
        );
        assert_eq!(p.rejected(), 1);
        assert!(Plausibility::from_speed_and_resolution(720.0, 0.002, 2).is_err());
    }
}
