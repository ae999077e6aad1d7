//! `[identified]`: where the plant parameters of a profile overlay written by
//! `polyknee identify` come from.
//!
//! Informative only: nothing reads it to run. An empty `recording` means "not identified".

use serde::{Deserialize, Serialize};

/// One estimated parameter: its profile key, the value written, its standard deviation and
/// the prior it started from.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct IdentifiedParameter {
    /// The profile key (`motor.max_speed_rpm` …).
    pub key: String,
    /// The value written, in the key's unit.
    pub value: f64,
    /// Its standard deviation (jackknife over the recording's segments), same unit.
    pub sigma: f64,
    /// The prior (the value the fit started from), same unit.
    pub prior: f64,
}

/// Provenance of identified plant parameters (`polyknee identify --out FILE` writes it).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct IdentifiedInfo {
    /// The run directory (or MCAP file) identified from; empty: not identified.
    pub recording: String,
    /// Seconds of the recording fitted (its first part).
    pub training_s: f64,
    /// Seconds of the recording only checked (the rest).
    pub validation_s: f64,
    /// Segments the simulation restarted at (multiple shooting), training and validation.
    pub segments: u64,
    /// NRMSE fit of the knee angle on the validation part, %.
    pub validation_fit_knee_pct: f64,
    /// NRMSE fit of the drive's speed on the validation part, % (0: not fitted).
    pub validation_fit_speed_pct: f64,
    /// NRMSE fit of the drive's torque on the validation part, % (0: not recorded).
    pub validation_fit_torque_pct: f64,
    /// The parameters written, each with its spread.
    pub parameters: Vec<IdentifiedParameter>,
    /// The parameters asked for that the recording could not determine (left at the defaults,
    /// not written), each with why.
    pub not_identifiable: Vec<String>,
    /// The optimiser and its crate.
    pub optimiser: String,
    /// The polyknee version that identified them.
    pub polyknee_version: String,
}
