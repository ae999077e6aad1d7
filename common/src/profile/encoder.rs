//! `[encoder]`: the AMT203-V and its simulation.

use super::*;

/// `[encoder]`: the AMT203-V as the encoder service sees it.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderConfig {
    /// Counts per turn (AMT203-V: 12 bits = 4096).
    pub counts_per_turn: u64,
    /// Standard deviation of simulated noise, counts (0 = none).
    pub noise_counts: f64,
    /// SPI link of the `amt203` backend.
    pub link: SpiLink,
    /// Fastest physically possible linkage motion, deg/s: a larger step between two readings is
    /// rejected as implausible and counted.
    pub max_speed_deg_s: f64,
    /// The AMT203-V driver (timing, retries, device path, virtual address).
    pub amt203: crate::amt203::Amt203Config,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            counts_per_turn: 4096,
            noise_counts: 0.0,
            link: SpiLink::Virtual,
            max_speed_deg_s: 400.0,
            amt203: crate::amt203::Amt203Config::default(),
        }
    }
}

impl EncoderConfig {
    pub(super) fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(
            p,
            "counts_per_turn",
            self.counts_per_turn,
            256,
            1 << 20,
            "counts",
        )?;
        check_range(p, "noise_counts", self.noise_counts, 0.0, 50.0, "counts")?;
        check_range(
            p,
            "max_speed_deg_s",
            self.max_speed_deg_s,
            1.0,
            100_000.0,
            "deg/s",
        )?;
        self.amt203.validate(&crate::validate::key(p, "amt203"))
    }
}
