//! `[safety]`: the guard's limits.

use super::*;

/// `[safety]`: the motor service's guard.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// A command older than this many control periods is stale: the motor holds.
    pub command_deadline_periods: u64,
    /// Largest accepted speed command, rpm (beyond it: hold and count).
    pub max_command_rpm: f64,
    /// Largest change of the applied speed, rpm/s (the guard ramps faster commands).
    pub max_accel_rpm_per_s: f64,
    /// Soft limit of the range of motion at the extended end, degrees (inside 0..90): no
    /// motion further out (positive speed extends the rod and lowers the knee angle).
    pub soft_min_knee_deg: f64,
    /// Soft limit at the flexed end, degrees: no motion further out (negative speed).
    pub soft_max_knee_deg: f64,
    /// Disable the drive after holding this long without a valid command, s (0 = never).
    pub disable_after_hold_s: f64,
    /// Rod travel the motor would have caused while the encoder did not change by a single
    /// count, mm: beyond it the encoder is taken as frozen and the controller holds.
    pub frozen_travel_mm: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            command_deadline_periods: 3,
            max_command_rpm: 5000.0,
            max_accel_rpm_per_s: 60_000.0,
            soft_min_knee_deg: 2.0,
            soft_max_knee_deg: 88.0,
            disable_after_hold_s: 0.0,
            frozen_travel_mm: 3.0,
        }
    }
}

impl SafetyConfig {
    pub(super) fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(
            p,
            "command_deadline_periods",
            self.command_deadline_periods,
            1,
            100,
            "periods",
        )?;
        check_range(
            p,
            "max_command_rpm",
            self.max_command_rpm,
            0.0,
            10_000.0,
            "rpm",
        )
    }
}
