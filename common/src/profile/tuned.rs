//! `[tuned]`: where the gains of a profile overlay written by `polyknee tune` come from.
//!
//! Informative only: nothing reads it to run. An empty `controller` means "not tuned".

use serde::{Deserialize, Serialize};

/// Provenance of tuned gains (`polyknee tune --out FILE` writes it).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TunedInfo {
    /// The controller whose gains were searched (`smc`, `pid`, …); empty: not tuned.
    pub controller: String,
    /// The optimiser and its crate (`CMA-ES, cmaes 0.2.2`).
    pub optimiser: String,
    /// The optimiser's seed.
    pub seed: u64,
    /// The evaluation budget asked for (candidate gain sets).
    pub budget: u64,
    /// Candidate gain sets evaluated.
    pub evaluations: u64,
    /// True when the search was stopped (Ctrl-C) before its budget: the best so far.
    pub stopped_early: bool,
    /// The scenario directory searched over.
    pub scenarios_dir: String,
    /// The scenarios the objective took its worst case over (expected to follow).
    pub scenarios: Vec<String>,
    /// `--set` overrides the scenarios ran with while tuning (e.g. `run.duration_s=12`).
    pub overrides: Vec<String>,
    /// Scenarios only reported (expected to saturate: no gain moves a saturated pump).
    pub reported_only: Vec<String>,
    /// Random rigs per scenario the objective ran on (`--rigs`; 0: the scenarios as written).
    pub rigs: u64,
    /// The seed of those rigs (`--rig-seed`).
    pub rig_seed: u64,
    /// The quantile of the true RMS over every scenario × rig the objective took (`--quantile`;
    /// used when `rigs` > 0).
    pub quantile: f64,
    /// The objective of these gains, deg (docs/CONTROL.md "The objective").
    pub objective: f64,
    /// The objective of the default gains, deg.
    pub default_objective: f64,
    /// Worst-case RMS error of the true knee angle over `scenarios` (as written, no rigs) with
    /// these gains, deg: the tuning set's figure.
    pub worst_rms_true_error_deg: f64,
    /// The same with the default gains, deg.
    pub default_worst_rms_true_error_deg: f64,
    /// The validation scenario directory (`--validation`; empty: none), never searched over.
    pub validation_dir: String,
    /// Its scenarios expected to follow, those the validation figures take the worst case over.
    pub validation_scenarios: Vec<String>,
    /// Worst-case true RMS over `validation_scenarios` with these gains, deg (0: no validation
    /// set).
    pub validation_worst_rms_true_error_deg: f64,
    /// The same with the default gains, deg (0: no validation set).
    pub default_validation_worst_rms_true_error_deg: f64,
    /// Random rigs per scenario of the check (`--check-rigs`; 0: no check).
    pub check_rigs: u64,
    /// Their seed, other than `rig_seed` (the search never saw them).
    pub check_rig_seed: u64,
    /// 90th percentile of the true RMS over `scenarios` × the check's rigs with these gains, deg
    /// (0: no check).
    pub check_rigs_p90_rms_true_error_deg: f64,
    /// The same with the default gains, deg (0: no check).
    pub default_check_rigs_p90_rms_true_error_deg: f64,
    /// The polyknee version that tuned them.
    pub polyknee_version: String,
}
