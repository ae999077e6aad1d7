//! Counts → encoder angle → knee angle (eq. 1–7) → rod length (eq. 10). No I/O.

use polyknee_common::amt203::{Plausibility, PlausibilityLimitError};
use polyknee_common::kinematics::{FourBar, KinematicsError, rod_mm_from_knee_deg};
use polyknee_common::msg::{EncoderSample, Header, encoder_status};
use polyknee_common::profile::Profile;

/// Converts raw encoder counts into an [`EncoderSample`].
#[derive(Debug, Clone)]
pub struct EncoderCore {
    fourbar: FourBar,
    counts_per_turn: u32,
    last: Option<EncoderSample>,
    /// The one plausibility filter of every encoder path (model level, AMT203 over SPI).
    plausibility: Plausibility,
    /// The tick of the last conversion: ticks skipped since widen the plausibility limit.
    last_tick: Option<u64>,
    /// Readings rejected as implausible (a jump larger than the linkage can move).
    pub implausible: u64,
}

/// Why the encoder core could not be built from a profile.
#[derive(Debug, thiserror::Error)]
pub enum EncoderCoreError {
    /// The linkage of `[kinematics]` does not close.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// `encoder.max_speed_deg_s`, `run.rate_hz` and `encoder.counts_per_turn` give no limit.
    #[error("encoder.max_speed_deg_s: {0}")]
    Plausibility(#[from] PlausibilityLimitError),
}

impl EncoderCore {
    /// Builds the converter from the profile's linkage and encoder resolution; the
    /// plausibility limit comes from `encoder.max_speed_deg_s` over one control period.
    pub fn new(profile: &Profile) -> Result<Self, EncoderCoreError> {
        let counts_per_turn = profile.encoder.counts_per_turn as u32;
        Ok(Self {
            fourbar: FourBar::new(&profile.kinematics)?,
            counts_per_turn,
            last: None,
            plausibility: Plausibility::from_speed_and_resolution(
                profile.encoder.max_speed_deg_s,
                profile.run.period_s(),
                counts_per_turn,
            )?,
            last_tick: None,
            implausible: 0,
        })
    }

    /// Encoder angle at the centre of the count's bin, degrees.
    pub fn counts_to_deg(&self, counts: u32) -> f64 {
        (f64::from(counts % self.counts_per_turn) + 0.5) * 360.0 / f64::from(self.counts_per_turn)
    }

    /// One sample for `tick`. `None` (no reading) repeats the last good values with the
    /// `NO_READING` flag; an angle outside the linkage's range is flagged `OUT_OF_RANGE`.
    pub fn convert(&mut self, tick: u64, counts: Option<u32>) -> EncoderSample {
        // ticks the clock skipped (an overrun in real time): the shaft moved on meanwhile
        if let Some(prev) = self.last_tick
            && tick > prev + 1
        {
            self.plausibility.missed_periods(tick - prev - 1);
        }
        self.last_tick = Some(tick);
        let header = Header {
            tick,
            ..Header::default()
        };
        let Some(counts) = counts else {
            let mut s = self.last.unwrap_or_default();
            s.header = header;
            s.status |= encoder_status::NO_READING;
            // the shaft may move while no reading comes: the next limit widens
            self.plausibility.missed();
            return s;
        };
        if self.plausibility.judge(counts).is_err() {
            self.implausible += 1;
            let mut s = self.last.unwrap_or_default();
            s.header = header;
            s.counts = counts;
            s.status |= encoder_status::IMPLAUSIBLE;
            return s;
        }
        let encoder_deg = self.counts_to_deg(counts);
        match self.fourbar.knee_deg_from_encoder_deg(encoder_deg) {
            Ok(knee_deg) => {
                let s = EncoderSample {
                    header,
                    counts,
                    status: encoder_status::OK,
                    encoder_deg,
                    knee_deg,
                    rod_mm: rod_mm_from_knee_deg(knee_deg),
                };
                self.last = Some(s);
                self.plausibility.accept(counts);
                s
            }
            Err(_) => {
                let mut s = self.last.unwrap_or_default();
                s.header = header;
                s.counts = counts;
                s.encoder_deg = encoder_deg;
                s.status |= encoder_status::OUT_OF_RANGE;
                s
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::kinematics::knee_deg_from_rod_mm;

    #[test]
    fn counts_go_through_the_linkage_and_eq_10() {
        let p = Profile::default();
        let mut core = EncoderCore::new(&p).unwrap();
        let fb = FourBar::new(&p.kinematics).unwrap();
        // the encoder angle of a 40 deg knee, quantised to 12 bits
        let enc_deg = fb.encoder_deg_from_knee_deg(40.0).unwrap();
        let counts = (enc_deg / 360.0 * 4096.0).floor() as u32;
        let s = core.convert(7, Some(counts));
        assert_eq!(s.status, encoder_status::OK);
        assert_eq!(s.header.tick, 7);
        assert_eq!(s.counts, counts);
        // within one count of the knee (dθp/dθ4 < 3, one count = 0.088 deg of θ4)
        assert!((s.knee_deg - 40.0).abs() < 0.27, "{}", s.knee_deg);
        assert!((knee_deg_from_rod_mm(s.rod_mm) - s.knee_deg).abs() < 1e-6);
    }

    #[test]
    fn a_spike_is_rejected_and_counted_then_readings_resume() {
        let p = Profile::default();
        let mut core = EncoderCore::new(&p).unwrap();
        let fb = FourBar::new(&p.kinematics).unwrap();
        let c = (fb.encoder_deg_from_knee_deg(30.0).unwrap() / 360.0 * 4096.0) as u32;
        assert_eq!(core.convert(0, Some(c)).status, encoder_status::OK);
        assert_eq!(core.convert(1, Some(c + 1)).status, encoder_status::OK);
        let spike = core.convert(2, Some(c + 300));
        assert_ne!(spike.status & encoder_status::IMPLAUSIBLE, 0);
        assert_eq!(core.implausible, 1);
        assert_eq!(core.convert(3, Some(c + 2)).status, encoder_status::OK);
    }

    #[test]
    fn skipped_ticks_widen_the_limit_as_the_shaft_moved_meanwhile() {
        let p = Profile::default();
        let mut core = EncoderCore::new(&p).unwrap();
        let fb = FourBar::new(&p.kinematics).unwrap();
        let c = (fb.encoder_deg_from_knee_deg(30.0).unwrap() / 360.0 * 4096.0) as u32;
        assert_eq!(core.convert(0, Some(c)).status, encoder_status::OK);
        // 60 counts in one period is more than the linkage can move...
        let mut twin = core.clone();
        assert_ne!(
            twin.convert(1, Some(c + 60)).status & encoder_status::IMPLAUSIBLE,
            0
        );
        // ...but not over the ten periods a stalled clock skipped
        assert_eq!(core.convert(10, Some(c + 60)).status, encoder_status::OK);
        assert_eq!(core.implausible, 0);
    }

    #[test]
    fn missing_and_out_of_range_readings_are_flagged_not_guessed() {
        let p = Profile::default();
        let mut core = EncoderCore::new(&p).unwrap();
        let first = core.convert(0, None);
        assert_eq!(
            first.status & encoder_status::NO_READING,
            encoder_status::NO_READING
        );
        let fb = FourBar::new(&p.kinematics).unwrap();
        let good = (fb.encoder_deg_from_knee_deg(30.0).unwrap() / 360.0 * 4096.0) as u32;
        let ok = core.convert(1, Some(good));
        assert_eq!(ok.status, encoder_status::OK);
        // a count far outside the linkage's range (opposite side of the turn): a jump no
        // linkage can make in one period, so it is rejected as implausible
        let bad = core.convert(2, Some((good + 2048) % 4096));
        assert_ne!(bad.status & encoder_status::IMPLAUSIBLE, 0);
        assert_eq!(
            bad.knee_deg, ok.knee_deg,
            "keeps the last good angle, flagged"
        );
        let stale = core.convert(3, None);
        assert_ne!(stale.status & encoder_status::NO_READING, 0);
        assert_eq!(stale.header.tick, 3);
        // the same count as the very first reading: outside the linkage's range
        let mut fresh = EncoderCore::new(&p).unwrap();
        let out = fresh.convert(0, Some((good + 2048) % 4096));
        assert_ne!(out.status & encoder_status::OUT_OF_RANGE, 0);
    }
}
