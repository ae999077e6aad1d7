//! `polyknee tune`: a controller's gains searched by CMA-ES (crate `cmaes`) for the best worst
//! case over a scenario library, every candidate evaluated as in-process batch runs on all
//! cores; the result written as a profile overlay with its provenance (`[tuned]`).
//!
//! - [`space`]: the searched gains per controller, their bounds and scales;
//! - [`objective`]: J, the robust objective (worst-case true RMS error plus penalties);
//! - [`overlay`]: the TOML file written;
//! - [`generalise`]: the figures on scenarios and rigs the search never saw (the validation
//!   set, `--validation DIR`; random rigs of another seed, `--check-rigs N`).
//!
//! With `--rigs N` each candidate runs on N random rigs around every followable scenario
//! ([`crate::rigs`]), the same rigs for every candidate (common random numbers), and the RMS term
//! of J is their `--quantile`; without, the scenarios as written and the worst case.
//!
//! Deterministic: the optimiser's seed fixes every candidate, each candidate's runs depend on
//! the scenarios (and the rig seed) only, and results are gathered in candidate order whatever
//! the threads do.
//! Scenarios that are expected to saturate (`expect_follow = false`) are reported, not
//! optimised: no gain moves a pump at its speed limit.

pub mod generalise;
pub mod objective;
pub mod overlay;
pub mod space;

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use cmaes::{CMAESOptions, DVector};
use polyknee_common::profile::Scenario;

pub use generalise::SideBySide;
pub use objective::{Evaluation, evaluate, evaluate_on};
pub use space::Gain;

use crate::rigs::{MAX_RIGS, RigSpec};

/// The optimiser's initial step, in unit-box coordinates (a fifth of every range).
const INITIAL_STEP: f64 = 0.2;

/// What to tune and how.
#[derive(Debug, Clone)]
pub struct TuneOptions {
    /// Controller word (`smc`, `pid`).
    pub controller: String,
    /// The scenario directory.
    pub scenarios_dir: PathBuf,
    /// Most candidate gain sets to evaluate (rounded up to a whole generation).
    pub budget: usize,
    /// The optimiser's seed.
    pub seed: u64,
    /// Worker threads (at least 1).
    pub threads: usize,
    /// `--set` overrides applied to every scenario run.
    pub overrides: Vec<String>,
    /// Random rigs per followable scenario each candidate runs on (`--rigs`; 0: the scenarios
    /// as written, the worst case: today's objective exactly).
    pub rigs: usize,
    /// The seed of the rigs (`--rig-seed`).
    pub rig_seed: u64,
    /// The quantile of the true RMS over every scenario × rig that J takes, in (0, 1]
    /// (`--quantile`; used when `rigs` > 0).
    pub quantile: f64,
    /// The validation scenario directory (`--validation`); `None`: `validation/` inside the
    /// scenario directory when there is one, else no validation.
    pub validation: Option<PathBuf>,
    /// Random rigs per followable scenario of the check, drawn with [`TuneOptions::check_rig_seed`]
    /// (`--check-rigs`; 0: no check).
    pub check_rigs: usize,
}

/// The check's rig seed is the search's plus this (other rigs than the search's).
pub const CHECK_SEED_OFFSET: u64 = 1_000_000;

/// The quantile the check reports (the 90th percentile).
pub const CHECK_QUANTILE: f64 = 0.9;

impl TuneOptions {
    /// The defaults of `polyknee tune` for `controller` over `scenarios_dir`: budget 200, seed 1,
    /// one thread, no overrides, no rigs (rig seed 1, quantile 0.9), the default validation
    /// directory, a check on 50 rigs.
    pub fn new(controller: &str, scenarios_dir: &std::path::Path) -> Self {
        Self {
            controller: controller.into(),
            scenarios_dir: scenarios_dir.to_path_buf(),
            budget: 200,
            seed: 1,
            threads: 1,
            overrides: Vec::new(),
            rigs: 0,
            rig_seed: 1,
            quantile: 0.9,
            validation: None,
            check_rigs: 50,
        }
    }

    /// The rigs of the objective.
    pub fn rig_spec(&self) -> RigSpec {
        RigSpec {
            count: self.rigs,
            seed: self.rig_seed,
            quantile: self.quantile,
        }
    }

    /// The check's rig seed: the search's plus [`CHECK_SEED_OFFSET`].
    pub fn check_rig_seed(&self) -> u64 {
        self.rig_seed.wrapping_add(CHECK_SEED_OFFSET)
    }
}

/// A bad request: the message names the input and the fix.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// Not a controller `polyknee tune` can tune.
    #[error("--controller `{0}`: polyknee tune can tune {list}; pick one of them", list = space::TUNABLE.join(", "))]
    UnknownController(String),
    /// A budget of 0.
    #[error(
        "--budget 0: give the number of candidate gain sets to evaluate (at least 1, e.g. 200)"
    )]
    ZeroBudget,
    /// The scenario directory cannot be used.
    #[error("{0}")]
    Scenarios(String),
    /// More rigs than [`MAX_RIGS`] (`flag` is `--rigs` or `--check-rigs`).
    #[error(
        "{flag} {count}: at most {MAX_RIGS} rigs per scenario (every one is a run per candidate); pick fewer, e.g. {flag} 8"
    )]
    TooManyRigs {
        /// The flag.
        flag: &'static str,
        /// The count asked for.
        count: usize,
    },
    /// A quantile outside (0, 1].
    #[error(
        "--quantile {0}: give a quantile in (0, 1], e.g. 0.9 (the 90th percentile; 1: the worst rig)"
    )]
    Quantile(f64),
    /// `--validation DIR` is not a directory.
    #[error(
        "--validation `{0}`: no such directory; give a directory of scenario files (e.g. scenarios/validation) or leave the flag out"
    )]
    ValidationMissing(String),
    /// `--validation DIR` is the tuning directory itself.
    #[error(
        "--validation `{0}` is the scenario directory searched over; give scenarios the search does not see (e.g. scenarios/validation)"
    )]
    ValidationIsTuning(String),
    /// The validation directory cannot be used.
    #[error("--validation: {0}")]
    Validation(String),
    /// No scenario of the directory is expected to follow.
    #[error(
        "`{0}`: no scenario in it is expected to follow its reference (every one has expect_follow = false): nothing to optimise"
    )]
    NothingToFollow(String),
    /// The default gains do not run.
    #[error("the default gains do not run: {0}")]
    Defaults(String),
    /// The tuned or the default gains do not run on the tuning set as written, the validation
    /// set or the check's rigs.
    #[error("checking the gains on scenarios or rigs the search did not see: {0}")]
    Check(String),
    /// The optimiser refused its options.
    #[error("optimiser: {0}")]
    Optimiser(String),
}

/// Progress after one generation.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Candidates evaluated so far.
    pub evaluations: usize,
    /// The budget.
    pub budget: usize,
    /// Best J so far, deg.
    pub best: f64,
    /// Wall time so far, s.
    pub elapsed_s: f64,
}

/// The outcome of a search.
#[derive(Debug, Clone)]
pub struct TuneReport {
    /// The options it ran with.
    pub options: TuneOptions,
    /// The best gains (`(key, value)`), in the order of [`space::gains`].
    pub gains: Vec<(&'static str, f64)>,
    /// The default gains of the scenarios' profile, same order.
    pub default_gains: Vec<(&'static str, f64)>,
    /// The best gains over the followable scenarios (on the rigs with `--rigs`).
    pub best: Evaluation,
    /// The default gains over the same.
    pub defaults: Evaluation,
    /// The best gains on the followable scenarios as written (no rigs: `best` without them).
    pub nominal: Evaluation,
    /// Worst-case true RMS over the tuning set as written, tuned and default gains.
    pub tuning_set: SideBySide,
    /// The validation directory used, if any.
    pub validation_dir: Option<PathBuf>,
    /// Its followable scenarios' names.
    pub validation_scenarios: Vec<String>,
    /// The best gains on them (empty without validation).
    pub validation_results: Vec<crate::scenarios::ScenarioResult>,
    /// Worst-case true RMS over them, tuned and default gains.
    pub validation: SideBySide,
    /// 90th percentile of the true RMS over the tuning set × `check_rigs` rigs of the check's
    /// seed, tuned and default gains.
    pub check: SideBySide,
    /// The best gains on the scenarios only reported (expected to saturate).
    pub reported: Vec<crate::scenarios::ScenarioResult>,
    /// The followable scenarios' names.
    pub scenarios: Vec<String>,
    /// The reported-only scenarios' names.
    pub reported_only: Vec<String>,
    /// Candidates evaluated.
    pub evaluations: usize,
    /// Stopped (Ctrl-C) before the budget: the best so far.
    pub stopped_early: bool,
    /// The optimiser and its crate.
    pub optimiser: String,
}

/// `key=value` overrides of the gains at unit coordinates `z`.
fn sets(gains: &[Gain], z: &[f64]) -> Vec<String> {
    gains
        .iter()
        .zip(z)
        .map(|(g, &zi)| format!("{}={:?}", g.key, g.value(zi)))
        .collect()
}

/// Squared distance of `z` outside the unit box.
fn outside(z: &[f64]) -> f64 {
    z.iter().map(|&x| (x - x.clamp(0.0, 1.0)).powi(2)).sum()
}

/// The scenarios of a search: those the gains are tuned on (followable) and those only
/// reported (saturating).
struct Library {
    follow: Vec<Scenario>,
    saturate: Vec<Scenario>,
}

impl Library {
    fn load(opts: &TuneOptions) -> Result<Self, TuneError> {
        let all = Scenario::load_dir(&opts.scenarios_dir, &opts.overrides)
            .map_err(|e| TuneError::Scenarios(e.to_string()))?;
        let (follow, saturate): (Vec<Scenario>, Vec<Scenario>) =
            all.into_iter().partition(|s| s.expect_follow);
        if follow.is_empty() {
            return Err(TuneError::NothingToFollow(
                opts.scenarios_dir.display().to_string(),
            ));
        }
        Ok(Self { follow, saturate })
    }
}

/// What a CMA-ES search found: its best point in the unit box (if any), the evaluations it
/// made and whether `stop()` ended it early.
struct Searched {
    best_z: Option<Vec<f64>>,
    evaluations: usize,
    stopped_early: bool,
}

/// The CMA-ES search over `gains` (unit box, starting at `z0`) on `follow` (and its rigs), the
/// candidates of a generation in parallel on the current rayon pool.
fn search(
    opts: &TuneOptions,
    gains: &[space::Gain],
    follow: &[Scenario],
    z0: Vec<f64>,
    stop: &(dyn Fn() -> bool + Sync),
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Searched, TuneError> {
    let evaluations = AtomicUsize::new(0);
    let rigs = opts.rig_spec();
    let objective = |x: &DVector<f64>| -> f64 {
        evaluations.fetch_add(1, Ordering::Relaxed);
        let z: Vec<f64> = x.iter().copied().collect();
        let penalty = objective::BOUNDS_DEG * outside(&z);
        match evaluate_on(
            follow,
            &opts.controller,
            &opts.overrides,
            &sets(gains, &z),
            &rigs,
        ) {
            Ok(e) => e.objective + penalty,
            Err(_) => objective::FAILED + penalty,
        }
    };
    let t0 = std::time::Instant::now();
    let mut cma = CMAESOptions::new(z0, INITIAL_STEP)
        .seed(opts.seed)
        .max_function_evals(opts.budget)
        .build(objective)
        .map_err(|e| TuneError::Optimiser(format!("{e:?}")))?;
    let mut stopped_early = false;
    let best_z = {
        loop {
            let done = cma.next_parallel();
            let best = cma.overall_best_individual().map(|b| b.value);
            progress(Progress {
                evaluations: evaluations.load(Ordering::Relaxed),
                budget: opts.budget,
                best: best.unwrap_or(f64::NAN),
                elapsed_s: t0.elapsed().as_secs_f64(),
            });
            if done.is_some() {
                break;
            }
            if stop() {
                stopped_early = true;
                break;
            }
        }
        cma.overall_best_individual()
            .map(|b| b.point.iter().copied().collect::<Vec<f64>>())
    };
    drop(cma);
    Ok(Searched {
        best_z,
        evaluations: evaluations.load(Ordering::Relaxed),
        stopped_early,
    })
}

/// Refuses rig options the search cannot use.
fn check_rig_options(opts: &TuneOptions) -> Result<(), TuneError> {
    for (flag, count) in [("--rigs", opts.rigs), ("--check-rigs", opts.check_rigs)] {
        if count > MAX_RIGS {
            return Err(TuneError::TooManyRigs { flag, count });
        }
    }
    if !(opts.quantile > 0.0 && opts.quantile <= 1.0) {
        return Err(TuneError::Quantile(opts.quantile));
    }
    Ok(())
}

/// Runs the search; `stop()` is asked after every generation (true: keep the best so far),
/// `progress` is told after every generation. Every run goes on a pool of `opts.threads`.
pub fn tune(
    opts: &TuneOptions,
    stop: &(dyn Fn() -> bool + Sync),
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<TuneReport, TuneError> {
    if space::gains(&opts.controller).is_none() {
        return Err(TuneError::UnknownController(opts.controller.clone()));
    }
    if opts.budget == 0 {
        return Err(TuneError::ZeroBudget);
    }
    check_rig_options(opts)?;
    let library = Library::load(opts)?;
    let validation = generalise::Validation::load(opts)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .map_err(|e| TuneError::Optimiser(e.to_string()))?;
    pool.install(|| tune_on(opts, &library, validation.as_ref(), stop, progress))
}

/// [`tune`] on its loaded scenarios, on the current pool.
fn tune_on(
    opts: &TuneOptions,
    library: &Library,
    validation: Option<&generalise::Validation>,
    stop: &(dyn Fn() -> bool + Sync),
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<TuneReport, TuneError> {
    let Library { follow, saturate } = library;
    let base = &follow[0].profile;
    let gains = space::space(&opts.controller, base)
        .ok_or_else(|| TuneError::UnknownController(opts.controller.clone()))?;
    let rigs = opts.rig_spec();
    let default_gains: Vec<(&'static str, f64)> = gains
        .iter()
        .map(|g| (g.key, space::current(base, g.key).unwrap_or(f64::NAN)))
        .collect();
    let defaults = evaluate_on(follow, &opts.controller, &opts.overrides, &[], &rigs)
        .map_err(TuneError::Defaults)?;
    let z0: Vec<f64> = gains
        .iter()
        .zip(&default_gains)
        .map(|(g, &(_, v))| g.unit(v))
        .collect();
    let searched = search(opts, &gains, follow, z0, stop, progress)?;
    // The defaults compete too: the file never holds gains worse than what it replaces.
    let found = match searched.best_z {
        Some(z) => {
            let e = evaluate_on(
                follow,
                &opts.controller,
                &opts.overrides,
                &sets(&gains, &z),
                &rigs,
            )
            .map_err(TuneError::Defaults)?;
            (e.objective < defaults.objective).then_some((z, e))
        }
        None => None,
    };
    let (best_gains, best) = match found {
        Some((z, e)) => (
            gains
                .iter()
                .zip(&z)
                .map(|(g, &zi)| (g.key, g.value(zi)))
                .collect::<Vec<_>>(),
            e,
        ),
        None => (default_gains.clone(), defaults.clone()),
    };
    let reported = reported_on(opts, saturate, &best_gains);
    let figures = generalise::figures(opts, follow, validation, &best_gains, &best, &defaults)?;
    Ok(TuneReport {
        options: opts.clone(),
        gains: best_gains,
        default_gains,
        best,
        defaults,
        nominal: figures.nominal,
        tuning_set: figures.tuning_set,
        validation_dir: validation.map(|v| v.dir.clone()),
        validation_scenarios: validation
            .map(|v| v.follow.iter().map(|s| s.name.clone()).collect())
            .unwrap_or_default(),
        validation_results: figures.validation_results,
        validation: figures.validation,
        check: figures.check,
        reported,
        scenarios: follow.iter().map(|s| s.name.clone()).collect(),
        reported_only: saturate.iter().map(|s| s.name.clone()).collect(),
        evaluations: searched.evaluations,
        stopped_early: searched.stopped_early,
        optimiser: format!("CMA-ES (crate cmaes {})", CMAES_VERSION),
    })
}

/// The results of `gains` on the scenarios only reported (none when there are none or they
/// fail).
fn reported_on(
    opts: &TuneOptions,
    saturate: &[Scenario],
    gains: &[(&'static str, f64)],
) -> Vec<crate::scenarios::ScenarioResult> {
    if saturate.is_empty() {
        return Vec::new();
    }
    let best_sets: Vec<String> = gains.iter().map(|(k, v)| format!("{k}={v:?}")).collect();
    evaluate(saturate, &opts.controller, &opts.overrides, &best_sets)
        .map(|e| e.results)
        .unwrap_or_default()
}

/// The version of the `cmaes` crate this build links (Cargo.lock).
pub const CMAES_VERSION: &str = "0.2.2";

#[cfg(test)]
mod tests {
    #[test]
    fn the_cmaes_version_written_in_the_provenance_is_the_one_linked() {
        let lock = include_str!("../../../Cargo.lock");
        let want = format!("name = \"cmaes\"\nversion = \"{}\"", super::CMAES_VERSION);
        assert!(
            lock.contains(&want),
            "Cargo.lock has no {want}: update CMAES_VERSION"
        );
    }

    #[test]
    fn outside_is_the_squared_distance_from_the_unit_box() {
        assert_eq!(super::outside(&[0.5, 1.0, 0.0]), 0.0);
        assert!((super::outside(&[-0.5, 1.25]) - (0.25 + 0.0625)).abs() < 1e-15);
    }
}
