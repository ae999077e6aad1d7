//! `polyknee batch --scenarios DIR`: every scenario × controller of a directory of scenario
//! files ([`polyknee_common::profile::Scenario`]), each one [`crate::batch::run_batch`], run on
//! all cores (plain scoped threads taking the next job from a shared counter), then one table.
//!
//! The figures depend on the scenario, the controller and the seed only: the same inputs give
//! the same table and the same JSON, whatever the number of threads and their order.
//!
//! With `--rigs N` ([`rig_jobs`], [`rig_table`]) every scenario × controller also runs on N
//! random rigs drawn around the scenario ([`crate::rigs`], the rigs of `polyknee tune --rigs`),
//! reported as quantiles of the true RMS.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use polyknee_common::profile::{Profile, Scenario};
use serde::Serialize;

use crate::batch::{BatchError, run_batch};
use crate::record::{Row, RunFacts, Summary};

/// The figures of one scenario × controller run (t ≥ `run.settle_s` unless said otherwise).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioResult {
    /// Scenario name.
    pub scenario: String,
    /// Controller (`smc`, `pid`, `open-loop`).
    pub controller: String,
    /// The reference, in words.
    pub reference: String,
    /// Whether the scenario expects the actuator to follow the reference.
    pub expect_follow: bool,
    /// Max |error| of the measured knee angle, deg (as `polyknee batch`).
    pub max_error_deg: f64,
    /// RMS error of the measured knee angle, deg.
    pub rms_error_deg: f64,
    /// Max |error| of the true knee angle, deg.
    pub max_true_error_deg: f64,
    /// RMS error of the true knee angle, deg (the simulated leg, without the encoder's noise
    /// and quantisation: what `polyknee tune` minimises).
    pub rms_true_error_deg: f64,
    /// Periods with the command at the drive's speed limit, %.
    pub saturated_pct: f64,
    /// Chattering: total variation of the motor command per second, rpm/s.
    pub chattering_rpm_per_s: f64,
    /// Highest chamber pressure over the whole run, bar gauge.
    pub peak_pressure_bar: f64,
    /// Hydraulic energy the motor-pump delivered over the whole run, ∫max(0, Q·(p1 − p2))dt, J.
    pub energy_j: f64,
}

/// One run's figures from its rows.
pub fn figures(scenario: &Scenario, profile: &Profile, rows: &[Row]) -> ScenarioResult {
    let summary = Summary::new(profile, rows, RunFacts::default());
    let settle = profile.run.settle_s - 1e-9;
    let window: Vec<&Row> = rows.iter().filter(|r| r.t_s >= settle).collect();
    let tv: f64 = window
        .windows(2)
        .map(|w| (w[1].cmd_rpm - w[0].cmd_rpm).abs())
        .filter(|d| d.is_finite())
        .sum();
    let span = match (window.first(), window.last()) {
        (Some(a), Some(b)) if b.t_s > a.t_s => b.t_s - a.t_s,
        _ => f64::NAN,
    };
    let peak = rows
        .iter()
        .flat_map(|r| [r.p1_bar, r.p2_bar])
        .filter(|p| p.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    // mm³/s · bar = 1e-9 m³/s · 1e5 Pa = 1e-4 W
    let q_per_rpm = profile.hydraulics.flow_per_motor_rpm_mm3_s();
    let dt = profile.run.period_s();
    let energy: f64 = rows
        .iter()
        .map(|r| (q_per_rpm * r.motor_rpm * (r.p1_bar - r.p2_bar) * 1e-4).max(0.0) * dt)
        .filter(|e| e.is_finite())
        .sum();
    ScenarioResult {
        scenario: scenario.name.clone(),
        controller: summary.controller.clone(),
        reference: scenario.reference.clone(),
        expect_follow: scenario.expect_follow,
        max_error_deg: summary.max_abs_error_deg,
        rms_error_deg: summary.rms_error_deg,
        max_true_error_deg: summary.max_abs_true_error_deg,
        rms_true_error_deg: summary.rms_true_error_deg,
        saturated_pct: summary.saturated_fraction * 100.0,
        chattering_rpm_per_s: tv / span,
        peak_pressure_bar: peak,
        energy_j: energy,
    }
}

/// A run that could not start: the scenario and controller, and why.
#[derive(Debug, thiserror::Error)]
#[error("scenario `{scenario}` with {controller}: {source}")]
pub struct ScenarioRunError {
    /// Scenario name.
    pub scenario: String,
    /// Controller word.
    pub controller: String,
    /// The batch runner's error.
    #[source]
    pub source: Box<BatchError>,
}

/// One job's result and its wall time, s, or why it could not run.
type Outcome = Result<(ScenarioResult, f64), ScenarioRunError>;

/// One job: a scenario's profile with `controller.kind` set.
#[derive(Debug, Clone)]
pub struct Job {
    /// The scenario.
    pub scenario: Scenario,
    /// The profile with the controller chosen (and the rig's overrides).
    pub profile: Profile,
    /// The rig's index ([`crate::rigs::draw`]), `None` for the scenario as written.
    pub rig: Option<usize>,
}

/// The scenario × controller jobs, in scenario order then `controllers` order. A controller
/// word the profile does not take gives the profile's error for `controller.kind`.
pub fn jobs(
    scenarios: &[Scenario],
    controllers: &[String],
    extra: &[String],
) -> Result<Vec<Job>, String> {
    let mut out = Vec::new();
    for s in scenarios {
        for c in controllers {
            let mut sets = extra.to_vec();
            sets.push(format!("controller.kind=\"{c}\""));
            let reloaded = Scenario::load_on(&s.path, s.default_base.as_deref(), &sets)
                .map_err(|e| e.to_string())?;
            out.push(Job {
                scenario: s.clone(),
                profile: reloaded.profile,
                rig: None,
            });
        }
    }
    Ok(out)
}

/// The scenario × controller × rig jobs of `rigs` random rigs of `seed` around each scenario
/// ([`crate::rigs::draw`] on the scenario's profile, its overrides after `extra`), in scenario,
/// controller, then rig order.
pub fn rig_jobs(
    scenarios: &[Scenario],
    controllers: &[String],
    extra: &[String],
    rigs: usize,
    seed: u64,
) -> Result<Vec<Job>, String> {
    let mut out = Vec::new();
    for s in scenarios {
        let draws = crate::rigs::draws(&s.profile, &s.name, seed, rigs);
        for c in controllers {
            for (i, rig) in draws.iter().enumerate() {
                let mut sets = extra.to_vec();
                sets.extend(rig.iter().cloned());
                sets.push(format!("controller.kind=\"{c}\""));
                let reloaded = Scenario::load_on(&s.path, s.default_base.as_deref(), &sets)
                    .map_err(|e| format!("rig {i} of seed {seed}: {e}"))?;
                out.push(Job {
                    scenario: s.clone(),
                    profile: reloaded.profile,
                    rig: Some(i),
                });
            }
        }
    }
    Ok(out)
}

/// The true RMS of one scenario × controller over its random rigs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigFigures {
    /// Scenario name.
    pub scenario: String,
    /// Controller.
    pub controller: String,
    /// Whether the scenario expects the actuator to follow.
    pub expect_follow: bool,
    /// Rigs run.
    pub rigs: usize,
    /// Median true RMS, deg.
    pub p50_rms_true_error_deg: f64,
    /// 90th percentile, deg.
    pub p90_rms_true_error_deg: f64,
    /// Worst rig, deg.
    pub max_rms_true_error_deg: f64,
}

/// The figures of `results` (of [`rig_jobs`], same order) per scenario × controller, and per
/// controller over every followable scenario × rig (scenario `*`).
pub fn rig_figures(results: &[ScenarioResult]) -> Vec<RigFigures> {
    use crate::rigs::quantile;
    let figure = |scenario: &str, controller: &str, follow: bool, v: &[f64]| RigFigures {
        scenario: scenario.into(),
        controller: controller.into(),
        expect_follow: follow,
        rigs: v.len(),
        p50_rms_true_error_deg: quantile(v, 0.5),
        p90_rms_true_error_deg: quantile(v, 0.9),
        max_rms_true_error_deg: quantile(v, 1.0),
    };
    let mut out = Vec::new();
    let mut start = 0;
    while start < results.len() {
        let r = &results[start];
        let end = results[start..]
            .iter()
            .position(|x| x.scenario != r.scenario || x.controller != r.controller)
            .map_or(results.len(), |n| start + n);
        let v: Vec<f64> = results[start..end]
            .iter()
            .map(|x| x.rms_true_error_deg)
            .collect();
        out.push(figure(&r.scenario, &r.controller, r.expect_follow, &v));
        start = end;
    }
    let mut controllers: Vec<&str> = Vec::new();
    for r in results {
        if !controllers.contains(&r.controller.as_str()) {
            controllers.push(&r.controller);
        }
    }
    for c in controllers {
        let v: Vec<f64> = results
            .iter()
            .filter(|r| r.controller == c && r.expect_follow)
            .map(|r| r.rms_true_error_deg)
            .collect();
        if !v.is_empty() {
            out.push(figure("*", c, true, &v));
        }
    }
    out
}

/// The table of [`rig_figures`]: one line per scenario × controller, then per controller over
/// every followable scenario × rig (`*`).
pub fn rig_table(figures: &[RigFigures], seed: u64) -> String {
    let mut s = format!(
        "{:<16} {:<7} {:>5} {:>10} {:>10} {:>10}  true RMS over random rigs of seed {seed} [deg]\n",
        "scenario", "ctrl", "rigs", "p50", "p90", "max"
    );
    for f in figures {
        let name = if f.scenario == "*" {
            "* followable"
        } else {
            &f.scenario
        };
        s.push_str(&format!(
            "{:<16} {:<7} {:>5} {:>10.5} {:>10.5} {:>10.5}{}\n",
            name,
            f.controller,
            f.rigs,
            f.p50_rms_true_error_deg,
            f.p90_rms_true_error_deg,
            f.max_rms_true_error_deg,
            if f.expect_follow {
                ""
            } else {
                "  expected to saturate"
            }
        ));
    }
    s
}

/// Runs every job on `threads` threads (at least 1); `progress(done, total)` is called after
/// each one (from the worker threads). Results in job order, with each run's wall time, s.
pub fn run_jobs(
    jobs: &[Job],
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<(ScenarioResult, f64)>, ScenarioRunError> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Outcome>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(jobs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let t0 = std::time::Instant::now();
                    let out = run_batch(&job.profile)
                        .map(|rows| {
                            let r = figures(&job.scenario, &job.profile, &rows);
                            (r, t0.elapsed().as_secs_f64())
                        })
                        .map_err(|source| ScenarioRunError {
                            scenario: job.scenario.name.clone(),
                            controller: format!("{:?}", job.profile.controller.kind).to_lowercase(),
                            source: Box::new(source),
                        });
                    if let Ok(mut s) = slots.lock() {
                        s[i] = Some(out);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, jobs.len());
                }
            });
        }
    });
    let slots = slots.into_inner().unwrap_or_default();
    slots.into_iter().flatten().collect::<Result<Vec<_>, _>>()
}

/// The table of results, one line per scenario × controller.
pub fn table(results: &[ScenarioResult]) -> String {
    let mut s = format!(
        "{:<16} {:<7} {:>9} {:>9} {:>9} {:>7} {:>11} {:>8} {:>8}  {}\n",
        "scenario",
        "ctrl",
        "max [deg]",
        "rms [deg]",
        "true rms",
        "sat %",
        "chat rpm/s",
        "pk bar",
        "E [J]",
        "follow?"
    );
    for r in results {
        s.push_str(&format!(
            "{:<16} {:<7} {:>9.3} {:>9.3} {:>9.3} {:>7.1} {:>11.0} {:>8.1} {:>8.1}  {}\n",
            r.scenario,
            r.controller,
            r.max_error_deg,
            r.rms_error_deg,
            r.rms_true_error_deg,
            r.saturated_pct,
            r.chattering_rpm_per_s,
            r.peak_pressure_bar,
            r.energy_j,
            if r.expect_follow {
                "expected"
            } else {
                "expected to saturate"
            }
        ));
    }
    s
}

/// The results as CSV, one line per scenario × controller.
pub fn csv(results: &[ScenarioResult]) -> String {
    let mut s = String::from(
        "scenario,controller,expect_follow,max_error_deg,rms_error_deg,max_true_error_deg,\
         rms_true_error_deg,saturated_pct,chattering_rpm_per_s,peak_pressure_bar,energy_j\n",
    );
    for r in results {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            r.scenario,
            r.controller,
            r.expect_follow,
            r.max_error_deg,
            r.rms_error_deg,
            r.max_true_error_deg,
            r.rms_true_error_deg,
            r.saturated_pct,
            r.chattering_rpm_per_s,
            r.peak_pressure_bar,
            r.energy_j
        ));
    }
    s
}
