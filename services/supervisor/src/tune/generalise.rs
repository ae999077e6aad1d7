//! Does a search's result carry over? The figures `polyknee tune` reports beside its objective,
//! for the tuned and the default gains side by side:
//! - the **tuning set** as written (the scenario directory's followable scenarios, no rigs):
//!   worst-case true RMS;
//! - the **validation set** (`--validation DIR`, by default `validation/` inside the scenario
//!   directory): scenarios the search never reads ([`Scenario::load_dir`] takes the directory's
//!   top-level `*.toml` only), worst-case true RMS over those expected to follow;
//! - **random rigs of another seed** (`--check-rigs N`, seed [`super::TuneOptions::check_rig_seed`]):
//!   the 90th percentile of the true RMS over the tuning set × N rigs.

use std::path::PathBuf;

use polyknee_common::profile::Scenario;

use super::{CHECK_QUANTILE, Evaluation, TuneError, TuneOptions, evaluate_on};
use crate::rigs::RigSpec;
use crate::scenarios::ScenarioResult;

/// One figure for the tuned and the default gains, deg (`None`: not measured).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SideBySide {
    /// With the tuned gains, deg.
    pub tuned_deg: Option<f64>,
    /// With the default gains, deg.
    pub default_deg: Option<f64>,
}

/// The validation set: its directory and its followable scenarios (loaded with the `--set`
/// overrides).
#[derive(Debug, Clone)]
pub struct Validation {
    /// The directory.
    pub dir: PathBuf,
    /// Its scenarios expected to follow.
    pub follow: Vec<Scenario>,
}

impl Validation {
    /// The directory of `opts.validation`, or `validation/` in the scenario directory when it
    /// exists; `None` without either.
    pub fn dir(opts: &TuneOptions) -> Result<Option<PathBuf>, TuneError> {
        let dir = match &opts.validation {
            Some(d) if d.is_dir() => d.clone(),
            Some(d) => return Err(TuneError::ValidationMissing(d.display().to_string())),
            None => {
                let d = opts.scenarios_dir.join("validation");
                if !d.is_dir() {
                    return Ok(None);
                }
                d
            }
        };
        let same = match (dir.canonicalize(), opts.scenarios_dir.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            return Err(TuneError::ValidationIsTuning(dir.display().to_string()));
        }
        Ok(Some(dir))
    }

    /// Loads the validation set of `opts` ([`Validation::dir`]).
    pub fn load(opts: &TuneOptions) -> Result<Option<Self>, TuneError> {
        let Some(dir) = Self::dir(opts)? else {
            return Ok(None);
        };
        let all = Scenario::load_dir(&dir, &opts.overrides)
            .map_err(|e| TuneError::Validation(e.to_string()))?;
        Ok(Some(Self {
            dir,
            follow: all.into_iter().filter(|s| s.expect_follow).collect(),
        }))
    }
}

/// What [`figures`] measured.
#[derive(Debug, Clone)]
pub struct Figures {
    /// The tuned gains on the tuning set as written.
    pub nominal: Evaluation,
    /// Worst-case true RMS over the tuning set as written.
    pub tuning_set: SideBySide,
    /// The tuned gains on the validation set (empty without one).
    pub validation_results: Vec<ScenarioResult>,
    /// Worst-case true RMS over the validation set.
    pub validation: SideBySide,
    /// 90th percentile over the tuning set × the check's rigs.
    pub check: SideBySide,
}

/// The figures of `best_gains` and of the defaults (module doc); `best` and `defaults` are the
/// search's own evaluations, reused when the search ran without rigs.
pub fn figures(
    opts: &TuneOptions,
    follow: &[Scenario],
    validation: Option<&Validation>,
    best_gains: &[(&'static str, f64)],
    best: &Evaluation,
    defaults: &Evaluation,
) -> Result<Figures, TuneError> {
    let c = &opts.controller;
    let o = &opts.overrides;
    let tuned: Vec<String> = best_gains
        .iter()
        .map(|(k, v)| format!("{k}={v:?}"))
        .collect();
    let run = |s: &[Scenario], gains: &[String], rigs: &RigSpec| {
        evaluate_on(s, c, o, gains, rigs).map_err(TuneError::Check)
    };
    let (nominal, nominal_default) = if opts.rigs == 0 {
        (best.clone(), defaults.clone())
    } else {
        (
            run(follow, &tuned, &RigSpec::NONE)?,
            run(follow, &[], &RigSpec::NONE)?,
        )
    };
    let tuning_set = SideBySide {
        tuned_deg: Some(nominal.worst_rms_true_error_deg),
        default_deg: Some(nominal_default.worst_rms_true_error_deg),
    };
    let (validation_results, validation) = match validation {
        Some(v) if !v.follow.is_empty() => {
            let t = run(&v.follow, &tuned, &RigSpec::NONE)?;
            let d = run(&v.follow, &[], &RigSpec::NONE)?;
            let side = SideBySide {
                tuned_deg: Some(t.worst_rms_true_error_deg),
                default_deg: Some(d.worst_rms_true_error_deg),
            };
            (t.results, side)
        }
        _ => (Vec::new(), SideBySide::default()),
    };
    let check = if opts.check_rigs == 0 {
        SideBySide::default()
    } else {
        let rigs = RigSpec {
            count: opts.check_rigs,
            seed: opts.check_rig_seed(),
            quantile: CHECK_QUANTILE,
        };
        SideBySide {
            tuned_deg: Some(run(follow, &tuned, &rigs)?.rms_term_deg),
            default_deg: Some(run(follow, &[], &rigs)?.rms_term_deg),
        }
    };
    Ok(Figures {
        nominal,
        tuning_set,
        validation_results,
        validation,
        check,
    })
}
