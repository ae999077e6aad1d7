//! `polyknee identify RUN_DIR`: grey-box estimation of the plant parameters a real rig does not
//! know, from only what a rig measures — the applied commands, the drive's speed and torque
//! (`polyknee/motor/state`) and the AMT203-V's knee angle (`polyknee/encoder`), never
//! `polyknee/plant/state`.
//!
//! Two stages, each a Levenberg–Marquardt fit (crate `levenberg-marquardt`) of the plant's own
//! cores run on the recorded inputs, segment by segment (multiple shooting: each segment
//! restarts from the measured rod length, so a leak's drift does not swamp the fit):
//! - the drive ([`params::Stage::Motor`]): applied command → speed, `motor.*`;
//! - the EHA and leg ([`params::Stage::Plant`]): the drive's measured speed → knee angle and
//!   motor torque, leakage, seal friction, entrained air, the leg's mass; the drive's transport
//!   delay by a grid over whole periods first.
//!
//! The fit uses the first [`TRAINING_FRACTION`] of the recording; the rest reports the NRMSE fit.
//! Each parameter gets a standard deviation (linearised jackknife over segments,
//! [`solve::spread`]); one the recording cannot determine is reported as such, left at its
//! prior and never written. Priors come from `--prior PROFILE` (default: the built-in
//! profile), never from the recording's own profile, which in simulation holds the truth.
//!
//! - [`tape`]: the measured signals by tick; [`params`]: the catalogue; [`model`]: the
//!   simulation and residuals; [`solve`]: LM and the spread; [`overlay`]: the file written.

pub mod model;
pub mod overlay;
pub mod params;
pub mod solve;
pub mod study;
pub mod tape;

use std::path::{Path, PathBuf};

use polyknee_common::msg::{EncoderSample, MotorState};
use polyknee_common::profile::Profile;
use serde::Serialize;

use crate::regress::RecordedRun;
use model::{Signal, Simulator};
use params::{Param, Stage};
use solve::{Fit, Spread, spread};

/// Part of the recording the fit uses (the rest validates).
pub const TRAINING_FRACTION: f64 = 0.7;
/// Least recording identify accepts, s (of ticks with a motor state).
pub const MIN_RECORDING_S: f64 = 60.0;
/// Seconds at the start left out (the closed loop settling onto the reference).
const SKIP_S: f64 = 1.0;
/// Segment length of the motor stage, s.
const MOTOR_SEGMENT_S: f64 = 2.0;
/// Segment length of the plant stage, s.
const PLANT_SEGMENT_S: f64 = 4.0;
/// Evaluations of the plant stage's global search before LM.
const GLOBAL_BUDGET: usize = 160;
/// Largest transport delay the grid tries, periods.
const MAX_DELAY_PERIODS: u64 = 4;
/// Least sensitivity (Jacobian column norm, relative to the largest) of a determined parameter.
const MIN_SENSITIVITY: f64 = 1e-4;
/// Largest relative standard deviation of a determined parameter.
const MAX_RELATIVE_SIGMA: f64 = 0.25;
/// Default validation fit of the knee angle below which no overlay is written, %.
pub const DEFAULT_MIN_FIT_PCT: f64 = 80.0;

/// What `polyknee identify` is asked.
#[derive(Debug, Clone)]
pub struct IdentifyOptions {
    /// The run directory or MCAP file.
    pub input: PathBuf,
    /// Parameter keys to estimate (empty: all of [`params::ALL`]).
    pub params: Vec<String>,
    /// Where the priors come from (`None`: the built-in profile).
    pub prior: Option<PathBuf>,
    /// Validation fit of the knee angle below which the overlay is refused, %.
    pub min_fit_pct: f64,
    /// Worker threads.
    pub threads: usize,
}

/// Why identify cannot run.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The recording cannot be read.
    #[error("{0}")]
    Recording(String),
    /// A signal a parameter needs is not in the recording.
    #[error(
        "`{}` has no `{topic}` ({what}), which {params} need; record a run with the {service} service running (polyknee run --lockstep --set planner.kind=excitation …), or leave those out with --params",
        input.display()
    )]
    MissingSignal {
        /// The recording.
        input: PathBuf,
        /// The topic.
        topic: &'static str,
        /// What it carries.
        what: &'static str,
        /// The parameters that need it.
        params: String,
        /// The service that publishes it.
        service: &'static str,
    },
    /// Too short a recording.
    #[error(
        "`{}` holds {have_s:.1} s of the drive's states; identify needs at least {need_s:.0} s: record longer (polyknee run --lockstep --duration 120 --set planner.kind=excitation)",
        input.display()
    )]
    TooShort {
        /// The recording.
        input: PathBuf,
        /// Seconds it holds.
        have_s: f64,
        /// Seconds needed.
        need_s: f64,
    },
    /// An unknown parameter name.
    #[error("unknown parameter `{0}`; the identifiable ones are: {names}", names = params::names())]
    UnknownParam(String),
    /// The prior profile.
    #[error("the prior profile: {0}")]
    Prior(String),
    /// The pool.
    #[error("cannot start the worker pool: {0}")]
    Pool(String),
}

/// One parameter's result.
#[derive(Debug, Clone, Serialize)]
pub struct ParamResult {
    /// Profile key.
    pub key: &'static str,
    /// The stage that fitted it: `drive` or `plant`.
    pub stage: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// The estimate (the prior when not identifiable).
    pub value: f64,
    /// Its standard deviation, same unit.
    pub sigma: f64,
    /// The prior.
    pub prior: f64,
    /// The recording determined it.
    pub identifiable: bool,
    /// Why not, when not.
    pub reason: String,
}

/// NRMSE fits of the signals, %.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Fits {
    /// Knee angle.
    pub knee_pct: Option<f64>,
    /// The drive's speed.
    pub speed_pct: Option<f64>,
    /// The drive's torque.
    pub torque_pct: Option<f64>,
}

/// What identify found.
#[derive(Debug, Clone, Serialize)]
pub struct IdentifyReport {
    /// The recording.
    pub recording: String,
    /// Seconds of it fitted.
    pub training_s: f64,
    /// Seconds of it validated.
    pub validation_s: f64,
    /// Segments (training, validation) of the plant stage.
    pub segments: (usize, usize),
    /// The drive's torque was in the recording and in the fit.
    pub torque_used: bool,
    /// Largest |applied command| and |measured speed| of the recording, rpm.
    pub max_applied_rpm: f64,
    /// Largest |measured speed|, rpm.
    pub max_speed_rpm: f64,
    /// The drive's transport delay found by the grid, periods.
    pub transport_delay_periods: u64,
    /// The prior's ratio of seal breakaway to Coulomb force, kept by the overlay.
    pub breakaway_ratio: f64,
    /// Each parameter asked for.
    pub parameters: Vec<ParamResult>,
    /// Fits on the training part.
    pub training: Fits,
    /// Fits on the validation part.
    pub validation: Fits,
    /// Residual evaluations.
    pub evaluations: usize,
    /// Ctrl-C ended a fit early (the best so far is reported).
    pub stopped_early: bool,
    /// The optimiser.
    pub optimiser: String,
    /// Why the overlay is refused (`None`: it may be written).
    pub refused: Option<String>,
    /// Wall time, s.
    pub elapsed_s: f64,
}

/// Progress of a fit: stage, evaluations, best cost.
pub type Progress<'a> = &'a (dyn Fn(&str, usize, f64) + Sync);

/// The stage's free parameters with their start values, and the stage's result.
struct StageFit {
    results: Vec<ParamResult>,
    evaluations: usize,
    stopped: bool,
}

/// The recording's inputs, the priors, the selected parameters.
struct Setup {
    recording: String,
    base: Profile,
    prior: Profile,
    tape: tape::Tape,
    selected: Vec<&'static Param>,
    breakaway_ratio: f64,
}

fn setup(opts: &IdentifyOptions) -> Result<Setup, IdentifyError> {
    let selected: Vec<&'static Param> = if opts.params.is_empty() {
        params::ALL
            .iter()
            .filter(|p| params::by_default(p))
            .collect()
    } else {
        opts.params
            .iter()
            .map(|k| params::find(k.trim()).ok_or_else(|| IdentifyError::UnknownParam(k.clone())))
            .collect::<Result<_, _>>()?
    };
    let run =
        RecordedRun::load(&opts.input, &[]).map_err(|e| IdentifyError::Recording(e.to_string()))?;
    let names = |stage: Option<Stage>| {
        selected
            .iter()
            .filter(|p| stage.is_none_or(|s| p.stage == s))
            .map(|p| p.key)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let missing = |topic, what, params: String, service| IdentifyError::MissingSignal {
        input: opts.input.clone(),
        topic,
        what,
        params,
        service,
    };
    let motor: Vec<MotorState> = run.inputs().map_err(|_| {
        missing(
            "polyknee/motor/state",
            "the drive's speed, position and torque",
            names(None),
            "motor",
        )
    })?;
    let plant_params = names(Some(Stage::Plant));
    let encoder: Vec<EncoderSample> = if plant_params.is_empty() {
        run.inputs().unwrap_or_default()
    } else {
        run.inputs().map_err(|_| {
            missing(
                "polyknee/encoder",
                "the AMT203-V's knee angle",
                plant_params.clone(),
                "encoder",
            )
        })?
    };
    let tape = tape::Tape::new(&motor, &encoder, run.profile.run.period_s());
    if tape.duration_s() < MIN_RECORDING_S {
        return Err(IdentifyError::TooShort {
            input: opts.input.clone(),
            have_s: tape.duration_s(),
            need_s: MIN_RECORDING_S,
        });
    }
    let prior = Profile::load(opts.prior.as_deref(), &[])
        .map_err(|e| IdentifyError::Prior(e.to_string()))?;
    let f = &prior.disturbance.seal_friction;
    let breakaway_ratio = if f.coulomb_n > 0.0 {
        f.breakaway_n / f.coulomb_n
    } else {
        1.5
    };
    // the recording's profile less what is to be found: each selected parameter at its prior
    let mut base = run.profile.clone();
    for p in &selected {
        p.set(&mut base, p.get(&prior), breakaway_ratio);
    }
    Ok(Setup {
        recording: opts.input.display().to_string(),
        base,
        prior,
        tape,
        selected,
        breakaway_ratio,
    })
}

/// Runs identify; `stop()` is asked between evaluations (true: keep the best so far).
pub fn identify(
    opts: &IdentifyOptions,
    stop: &(dyn Fn() -> bool + Sync),
    progress: Progress<'_>,
) -> Result<IdentifyReport, IdentifyError> {
    let s = setup(opts)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .map_err(|e| IdentifyError::Pool(e.to_string()))?;
    Ok(pool.install(|| identify_on(opts, s, stop, progress)))
}

fn identify_on(
    opts: &IdentifyOptions,
    s: Setup,
    stop: &(dyn Fn() -> bool + Sync),
    progress: Progress<'_>,
) -> IdentifyReport {
    let t0 = std::time::Instant::now();
    let tape = &s.tape;
    let n = tape.samples.len();
    let skip = ((SKIP_S / tape.period_s) as usize).min(n);
    let split = skip + ((n - skip) as f64 * TRAINING_FRACTION) as usize;
    let ticks = |secs: f64| ((secs / tape.period_s) as usize).max(2 * model::BURN_IN_TICKS);
    let torque = tape.has_torque();
    let motor_train = tape.segments(skip, split, ticks(MOTOR_SEGMENT_S));
    let motor_val = tape.segments(split, n, ticks(MOTOR_SEGMENT_S));
    let plant_train = tape.segments(skip, split, ticks(PLANT_SEGMENT_S));
    let plant_val = tape.segments(split, n, ticks(PLANT_SEGMENT_S));
    let sim = |segments| Simulator {
        tape,
        segments,
        torque,
    };
    let (mt, mv, pt, pv) = (
        sim(&motor_train),
        sim(&motor_val),
        sim(&plant_train),
        sim(&plant_val),
    );
    let mut profile = s.base.clone();
    let mut results = Vec::new();
    let mut evaluations = 0;
    let mut stopped = false;
    // the drive
    let motor_params: Vec<&'static Param> = s
        .selected
        .iter()
        .copied()
        .filter(|p| p.stage == Stage::Motor)
        .collect();
    if !motor_params.is_empty() {
        let starts = start_values(&motor_params, &s);
        let f = fit_stage(&s, &mt, &profile, starts, Stage::Motor, 0, stop, &|e, c| {
            progress("drive", e, c)
        });
        apply(&mut profile, &f.results, s.breakaway_ratio);
        evaluations += f.evaluations;
        stopped |= f.stopped;
        results.extend(f.results);
    }
    // the EHA and leg: the delay first, on a grid at the priors
    let plant_params: Vec<&'static Param> = s
        .selected
        .iter()
        .copied()
        .filter(|p| p.stage == Stage::Plant)
        .collect();
    let mut delay = s.prior.disturbance.drive.transport_delay_periods;
    if !plant_params.is_empty() {
        profile.disturbance.drive.transport_delay_periods = delay;
        let starts = start_values(&plant_params, &s);
        let mut f = fit_stage(
            &s,
            &pt,
            &profile,
            starts,
            Stage::Plant,
            GLOBAL_BUDGET,
            stop,
            &|e, c| progress("plant", e, c),
        );
        evaluations += f.evaluations;
        stopped |= f.stopped;
        // the delay on a grid of whole periods at the fitted values; a better one is fitted again
        let mut fitted = profile.clone();
        apply(&mut fitted, &f.results, s.breakaway_ratio);
        let cost = |d: u64| {
            let mut p = fitted.clone();
            p.disturbance.drive.transport_delay_periods = d;
            pt.plant(&p)
                .map(|r| r.iter().flatten().map(|v| v * v).sum::<f64>())
                .unwrap_or(f64::INFINITY)
        };
        let costs: Vec<f64> = (0..=MAX_DELAY_PERIODS).map(cost).collect();
        evaluations += costs.len();
        let best = (0..=MAX_DELAY_PERIODS)
            .min_by(|a, b| costs[*a as usize].total_cmp(&costs[*b as usize]))
            .unwrap_or(delay);
        if best != delay && !stopped {
            delay = best;
            profile.disturbance.drive.transport_delay_periods = delay;
            let starts = plant_params
                .iter()
                .zip(&f.results)
                .map(|(p, r)| (*p, r.value))
                .collect();
            f = fit_stage(&s, &pt, &profile, starts, Stage::Plant, 0, stop, &|e, c| {
                progress("plant", e, c)
            });
            evaluations += f.evaluations;
            stopped |= f.stopped;
        }
        apply(&mut profile, &f.results, s.breakaway_ratio);
        results.extend(f.results);
    }
    let fits = |m: &Simulator, p: &Simulator| {
        let motor = (!motor_params.is_empty()).then(|| m.motor(&profile));
        let plant = (!plant_params.is_empty())
            .then(|| p.plant(&profile))
            .flatten();
        Fits {
            speed_pct: motor
                .as_ref()
                .and_then(|r| model::fit_pct(&m.motor_layout(), r, Signal::Speed)),
            knee_pct: plant
                .as_ref()
                .and_then(|r| model::fit_pct(&p.plant_layout(), r, Signal::Knee)),
            torque_pct: plant
                .as_ref()
                .filter(|_| torque)
                .and_then(|r| model::fit_pct(&p.plant_layout(), r, Signal::Torque)),
        }
    };
    let training = fits(&mt, &pt);
    let validation = fits(&mv, &pv);
    let refused = refusal(&results, &validation, opts.min_fit_pct, &plant_params);
    IdentifyReport {
        recording: s.recording.clone(),
        training_s: (split - skip) as f64 * tape.period_s,
        validation_s: (n - split) as f64 * tape.period_s,
        segments: (plant_train.len(), plant_val.len()),
        torque_used: torque,
        max_applied_rpm: tape.max_applied_rpm(),
        max_speed_rpm: tape.max_speed_rpm(),
        transport_delay_periods: delay,
        breakaway_ratio: s.breakaway_ratio,
        parameters: results,
        training,
        validation,
        evaluations,
        stopped_early: stopped,
        optimiser: optimiser(),
        refused,
        elapsed_s: t0.elapsed().as_secs_f64(),
    }
}

/// The optimiser and its crate version (Cargo.lock).
pub fn optimiser() -> String {
    format!(
        "Levenberg-Marquardt (crate levenberg-marquardt {}), multiple shooting",
        LM_VERSION
    )
}

/// The version of the `levenberg-marquardt` crate this build links.
const LM_VERSION: &str = "0.14.0";

/// Writes the identifiable results into `p`.
fn apply(p: &mut Profile, results: &[ParamResult], ratio: f64) {
    for r in results.iter().filter(|r| r.identifiable) {
        if let Some(param) = params::find(r.key) {
            param.set(p, r.value, ratio);
        }
    }
}

/// Why the overlay must not be written without `--force`.
fn refusal(
    results: &[ParamResult],
    validation: &Fits,
    min_fit_pct: f64,
    plant_params: &[&Param],
) -> Option<String> {
    let not: Vec<String> = results
        .iter()
        .filter(|r| !r.identifiable)
        .map(|r| format!("{} ({})", r.key, r.reason))
        .collect();
    if !not.is_empty() {
        return Some(format!(
            "not identifiable from this recording: {}; record the excitation experiment (planner.kind = \"excitation\", at least 120 s) or leave them out with --params; --force writes the others",
            not.join("; ")
        ));
    }
    if !plant_params.is_empty() {
        match validation.knee_pct {
            Some(f) if f >= min_fit_pct => {}
            Some(f) => {
                return Some(format!(
                    "the knee angle's validation fit is {f:.1} %, under --min-fit {min_fit_pct} %: the model does not predict this rig; record a richer excitation, check the profile's kinematics and hydraulics, or --force"
                ));
            }
            None => return Some("no validation segment: record longer".into()),
        }
    }
    None
}

/// Fits `free` of `stage` on `sim` from `profile`; refits without those the first fit could
/// not determine.
#[allow(clippy::too_many_arguments)]
fn fit_stage(
    s: &Setup,
    sim: &Simulator,
    profile: &Profile,
    mut starts: Vec<(&'static Param, f64)>,
    stage: Stage,
    global_budget: usize,
    stop: &(dyn Fn() -> bool + Sync),
    progress: solve::Progress<'_>,
) -> StageFit {
    let free: Vec<&'static Param> = starts.iter().map(|(p, _)| *p).collect();
    let mut evaluations = 0;
    let mut stopped = false;
    let mut verdicts: Vec<Option<String>> = vec![None; free.len()];
    let mut values: Vec<f64> = starts.iter().map(|(_, v)| *v).collect();
    let mut sigmas = vec![0.0; free.len()];
    // at most two rounds: all, then without the undetermined
    for round in 0..2 {
        let active: Vec<usize> = (0..free.len()).filter(|&i| verdicts[i].is_none()).collect();
        if active.is_empty() {
            break;
        }
        let mut base = profile.clone();
        for (i, (p, v)) in starts.iter().enumerate() {
            if !active.contains(&i) {
                p.set(&mut base, *v, s.breakaway_ratio);
            }
        }
        let active_starts: Vec<(&'static Param, f64)> = active.iter().map(|&i| starts[i]).collect();
        let make = || {
            Fit::new(
                sim,
                base.clone(),
                active_starts.clone(),
                stage,
                s.breakaway_ratio,
                stop,
                progress,
            )
        };
        // the solver takes its problem by value; a second one answers the spread. The plant's
        // first round starts from a global search
        let fit = make();
        let theta0 = if stage == Stage::Plant && round == 0 && global_budget > 0 {
            fit.global(global_budget)
        } else {
            vec![0.0; active_starts.len()]
        };
        let solved = fit.solve_from(theta0);
        let fit = make();
        evaluations += solved.evaluations;
        stopped |= solved.stopped;
        let theta = nalgebra::DVector::from_column_slice(&solved.theta);
        let spread_at = fit
            .jacobian_at(&theta)
            .map(|(j, r)| {
                let lens = segment_lens(&fit, &solved.theta);
                spread(&j, &r, &lens)
            })
            .unwrap_or(Spread {
                sigma: vec![f64::INFINITY; active.len()],
                sensitivity: vec![0.0; active.len()],
                correlation: Vec::new(),
            });
        evaluations += active.len() + 1;
        let vals = fit.values_at(&solved.theta);
        tracing::debug!(
            ?stage,
            cost = solved.cost,
            evaluations = solved.evaluations,
            termination = %solved.termination,
            values = ?vals,
            delay = profile.disturbance.drive.transport_delay_periods,
            "identify: a fit ended"
        );
        let slopes = fit.slopes_at(&solved.theta);
        let mut dropped = false;
        for (a, &i) in active.iter().enumerate() {
            let p = free[i];
            let sigma = spread_at.sigma[a] * slopes[a].abs();
            values[i] = vals[a];
            sigmas[i] = sigma;
            if let Some(why) = undetermined(p, vals[a], sigma, spread_at.sensitivity[a], s) {
                verdicts[i] = Some(why);
                starts[i].1 = p.get(&s.prior);
                dropped = true;
            } else {
                starts[i].1 = vals[a];
            }
        }
        if !dropped || stopped {
            break;
        }
    }
    let results = free
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let prior = p.get(&s.prior);
            let ok = verdicts[i].is_none();
            ParamResult {
                key: p.key,
                stage: match p.stage {
                    Stage::Motor => "drive",
                    Stage::Plant => "plant",
                },
                unit: p.unit,
                value: if ok { values[i] } else { prior },
                sigma: sigmas[i],
                prior,
                identifiable: ok,
                reason: verdicts[i].clone().unwrap_or_default(),
            }
        })
        .collect();
    StageFit {
        results,
        evaluations,
        stopped,
    }
}

/// Residual counts per segment at `theta`.
fn segment_lens(fit: &Fit, theta: &[f64]) -> Vec<usize> {
    fit.per_segment(theta)
        .map(|r| r.iter().map(Vec::len).collect())
        .unwrap_or_default()
}

/// Where the search of `free` starts.
fn start_values(free: &[&'static Param], s: &Setup) -> Vec<(&'static Param, f64)> {
    free.iter()
        .map(|p| (*p, start_value(p, &s.prior, &s.tape)))
        .collect()
}

/// Where a parameter's search starts: the prior; the speed limit just above the fastest
/// speed the drive reached when the commands went beyond it (a limit above every command has
/// no effect to fit).
fn start_value(p: &Param, prior: &Profile, tape: &tape::Tape) -> f64 {
    let v = p.get(prior);
    if p.key == "motor.max_speed_rpm" {
        let (applied, reached) = (tape.max_applied_rpm(), tape.max_speed_rpm());
        if applied > 1.03 * reached && reached > 0.0 {
            return v.min(1.02 * reached);
        }
    }
    v
}

/// Why the recording does not determine `p` (`None`: it does).
fn undetermined(p: &Param, value: f64, sigma: f64, sensitivity: f64, s: &Setup) -> Option<String> {
    if sensitivity < MIN_SENSITIVITY || !sigma.is_finite() {
        let mut why = format!("the recording does not excite it: it needs {}", p.needs);
        if p.key == "motor.max_speed_rpm" {
            why += &format!(
                "; the largest applied command was {:.0} rpm and the drive reached {:.0} rpm",
                s.tape.max_applied_rpm(),
                s.tape.max_speed_rpm()
            );
        }
        if matches!(
            p.key,
            "disturbance.seal_friction.coulomb_n" | "disturbance.gravity.mass_kg"
        ) && !s.tape.has_torque()
        {
            why += "; the drive's torque is not in the recording";
        }
        return Some(why);
    }
    let scale = value.abs().max(p.get(&s.prior).abs() * 0.25);
    if scale > 0.0 && sigma / scale > MAX_RELATIVE_SIGMA {
        return Some(format!(
            "poorly determined: {value:.4} ± {sigma:.4} {} (more than {:.0} %); it needs {}",
            p.unit,
            100.0 * MAX_RELATIVE_SIGMA,
            p.needs
        ));
    }
    None
}

/// The run directory `input` names, for the overlay's name.
pub fn recording_name(input: &Path) -> String {
    input
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_lm_version_written_in_the_provenance_is_the_one_linked() {
        let lock = include_str!("../../../Cargo.lock");
        let want = format!(
            "name = \"levenberg-marquardt\"\nversion = \"{}\"",
            super::LM_VERSION
        );
        assert!(
            lock.contains(&want),
            "Cargo.lock has no {want}: update LM_VERSION"
        );
    }
}
