//! Counts → encoder angle → knee angle (eq. 1–7) → rod length (eq. 10). No I/O.

use polyknee_common::kinematics::{FourBar, KinematicsError, rod_mm_from_knee_deg};
use polyknee_common::msg::{EncoderSample, Header, encoder_status};
use polyknee_common::profile::Profile;

/// Converts raw encoder counts into an [`EncoderSample`].
#[derive(Debug, Clone)]
pub struct EncoderCore {
    fourbar: FourBar,
    counts_per_turn: u32,
    last: Option<EncoderSample>,
}

impl EncoderCore {
    /// Builds the converter from the profile's linkage and encoder resolution.
    pub fn new(profile: &Profile) -> Result<Self, KinematicsError> {
        Ok(Self {
            fourbar: FourBar::new(&profile.kinematics)?,
            counts_per_turn: profile.encoder.counts_per_turn as u32,
            last: None,
        })
    }

    /// Encoder angle at the centre of the count's bin, degrees.
    pub fn counts_to_deg(&self, counts: u32) -> f64 {
        (f64::from(counts % self.counts_per_turn) + 0.5) * 360.0 / f64::from(self.counts_per_turn)
    }

    /// One sample for `tick`. `None` (no reading) repeats the last good values with the
    /// `NO_READING` flag; an angle outside the linkage's range is flagged `OUT_OF_RANGE`.
    pub fn convert(&mut self, tick: u64, counts: Option<u32>) -> EncoderSample {
        let header = Header {
            tick,
            ..Header::default()
        };
        let Some(counts) = counts else {
            let mut s = self.last.unwrap_or_default();
            s.header = header;
            s.status |= encoder_status::NO_READING;
            return s;
        };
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
