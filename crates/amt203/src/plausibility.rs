//! Plausibility filter for AMT203 positions. The AMT203 has no checksum (notes §10.3), so a
//! corrupted byte reads as a valid position: a step larger than the shaft can physically turn
//! in the elapsed sample periods is rejected and counted.

use std::fmt;

use super::codec::{COUNTS_PER_TURN, Counts, DEG_PER_COUNT};

/// Rejects position steps larger than possible in the elapsed sample periods.
///
/// The limit grows with the periods since the last accepted sample (`max · periods`), so after
/// a real fast move during a run of rejected or missed samples the filter catches up instead
/// of rejecting forever. The first sample (or the first after [`Plausibility::reset`]) is
/// always accepted. Steps are taken the short way round the 4096-count wrap.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plausibility {
    max_step_counts_per_sample: u16,
    last: Option<Counts>,
    periods_since_accept: u32,
    rejected: u64,
}

/// A position step the filter rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Implausible {
    /// The step from the last accepted position, counts (signed, short way round).
    pub step_counts: i16,
    /// The largest step allowed for the elapsed periods, counts.
    pub allowed_counts: u32,
    /// Sample periods since the last accepted position.
    pub periods: u32,
}

impl fmt::Display for Implausible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "AMT203 position jumped {} counts ({:.1} deg) in {} sample period(s), more than the \
             {} counts the shaft can turn: rejected as a glitch (the AMT203 has no checksum); \
             check the SPI wiring and shielding, or raise the plausibility speed limit",
            self.step_counts,
            f64::from(self.step_counts) * DEG_PER_COUNT,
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
}

impl fmt::Display for PlausibilityLimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "AMT203 plausibility limit from {} deg/s over {} s is not a finite positive step \
             below half a turn (2048 counts): use a positive speed and period whose product is \
             below 180 deg",
            self.max_speed_deg_per_s, self.period_s
        )
    }
}

impl std::error::Error for PlausibilityLimitError {}

impl Plausibility {
    /// A filter allowing `max_step_counts_per_sample` counts per sample period (at least 1,
    /// at most 2047: beyond half a turn any reading would pass).
    pub fn new(max_step_counts_per_sample: u16) -> Self {
        Self {
            max_step_counts_per_sample: max_step_counts_per_sample.clamp(1, 2047),
            last: None,
            periods_since_accept: 0,
            rejected: 0,
        }
    }

    /// The limit from the fastest physical shaft speed, deg/s, and the sample period, s:
    /// `ceil(speed · period / 0.0879°) + 1` counts (the +1 covers quantisation: two readings
    /// of a motion of n counts can differ by n + 1). E.g. 8000 rpm (the AMT203's own limit,
    /// 48 000 deg/s) at 2 ms gives 1094 counts; a knee linkage at 720 deg/s gives 18.
    pub fn from_speed(
        max_speed_deg_per_s: f64,
        period_s: f64,
    ) -> Result<Self, PlausibilityLimitError> {
        let err = PlausibilityLimitError {
            max_speed_deg_per_s,
            period_s,
        };
        let counts = (max_speed_deg_per_s * period_s / DEG_PER_COUNT).ceil() + 1.0;
        let ok = max_speed_deg_per_s > 0.0 && period_s > 0.0 && counts.is_finite();
        if !ok || counts >= f64::from(COUNTS_PER_TURN / 2) {
            return Err(err);
        }
        Ok(Self::new(counts as u16))
    }

    /// The limit, counts per sample period.
    pub fn max_step_counts_per_sample(&self) -> u16 {
        self.max_step_counts_per_sample
    }

    /// Checks one sample (call once per sample period). `Ok` passes the position through and
    /// makes it the new reference; `Err` rejects it, counts it and keeps the old reference.
    pub fn check(&mut self, counts: Counts) -> Result<Counts, Implausible> {
        let periods = self.periods_since_accept.saturating_add(1);
        let Some(last) = self.last else {
            self.accept(counts);
            return Ok(counts);
        };
        let allowed = u32::from(self.max_step_counts_per_sample).saturating_mul(periods);
        let step = counts.step_from(last);
        if u32::from(step.unsigned_abs()) <= allowed {
            self.accept(counts);
            return Ok(counts);
        }
        self.rejected += 1;
        self.periods_since_accept = periods;
        Err(Implausible {
            step_counts: step,
            allowed_counts: allowed,
            periods,
        })
    }

    /// A sample period passed without a reading (bus or protocol error): widens the next limit.
    pub fn missed(&mut self) {
        self.periods_since_accept = self.periods_since_accept.saturating_add(1);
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

    /// The last accepted position.
    pub fn last(&self) -> Option<Counts> {
        self.last
    }

    fn accept(&mut self, counts: Counts) {
        self.last = Some(counts);
        self.periods_since_accept = 0;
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
        assert_eq!(p.last(), Some(Counts(1010)));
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
}
