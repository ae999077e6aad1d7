//! The objective `polyknee tune` minimises, and one candidate's evaluation.
//!
//! J = max over the followable scenarios of the true knee's RMS error (t ≥ `run.settle_s`), deg
//!     — with random rigs ([`RigSpec`], `--rigs N`), its Q-quantile over every scenario × rig
//!     (`--quantile Q`, nearest rank; the penalties then take their worst over every run)
//!   + [`CHATTER_DEG_PER_10K`] per 10,000 rpm/s of the worst chattering (total variation of the
//!     motor command per second)
//!   + [`SATURATION_DEG_PER_PCT`] per % of periods at the speed limit (worst scenario)
//!   + [`RELIEF_DEG`] (+ 1 deg per bar above the threshold) when a chamber reaches the relief
//!     valve ([`RELIEF_MARGIN_BAR`] below its setting)
//!   + [`BOUNDS_DEG`] per squared unit-box distance of a candidate outside its bounds.
//!
//! A candidate whose profile is rejected or whose run fails scores [`FAILED`] (finite, so the
//! optimiser ranks it last instead of stopping).

use polyknee_common::profile::Scenario;
use rayon::prelude::*;

use crate::batch::run_batch;
use crate::rigs::{self, RigSpec};
use crate::scenarios::{ScenarioResult, figures};

/// Chattering weight, deg per 10,000 rpm/s (the default SMC's ≈ 17,000 rpm/s costs 0.0034°,
/// a tenth of its worst RMS error; the default PID's ≈ 196,000 rpm/s 0.039°).
pub const CHATTER_DEG_PER_10K: f64 = 0.002;
/// Saturation weight, deg per % of periods at the speed limit.
pub const SATURATION_DEG_PER_PCT: f64 = 0.001;
/// Penalty of any pressure at the relief valve, deg.
pub const RELIEF_DEG: f64 = 1.0;
/// A peak this close below `hydraulics.relief_bar` counts as reaching the valve, bar.
pub const RELIEF_MARGIN_BAR: f64 = 1.0;
/// Weight of the squared distance outside the unit box, deg.
pub const BOUNDS_DEG: f64 = 1.0;
/// The score of a candidate that cannot run, deg.
pub const FAILED: f64 = 1000.0;

/// One candidate's figures over a set of scenarios.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// J (module doc), without the bounds term, deg.
    pub objective: f64,
    /// Worst-case RMS error of the true knee angle over every run, deg.
    pub worst_rms_true_error_deg: f64,
    /// The RMS term of J: the worst case without rigs, the quantile over every scenario × rig
    /// with them, deg.
    pub rms_term_deg: f64,
    /// Each run's figures, in scenario order (then rig order).
    pub results: Vec<ScenarioResult>,
}

/// J of `results` (module doc) without the bounds term; `relief_bar[i]` is scenario i's relief
/// setting. Returns (J, worst true RMS), deg.
pub fn score(results: &[ScenarioResult], relief_bar: &[f64]) -> (f64, f64) {
    score_with(results, relief_bar, None)
}

/// As [`score`], with the RMS term the `q`-quantile of the true RMS over `results` when `q` is
/// given ([`rigs::quantile`]). Returns (J, the RMS term), deg.
pub fn score_with(results: &[ScenarioResult], relief_bar: &[f64], q: Option<f64>) -> (f64, f64) {
    let worst = |f: &dyn Fn(&ScenarioResult) -> f64| {
        results.iter().map(f).fold(0.0_f64, |a, b| {
            if b.is_finite() {
                a.max(b)
            } else {
                f64::INFINITY
            }
        })
    };
    let rms = match q {
        None => worst(&|r| r.rms_true_error_deg),
        Some(q) => {
            let v: Vec<f64> = results.iter().map(|r| r.rms_true_error_deg).collect();
            rigs::quantile(&v, q)
        }
    };
    let chatter = worst(&|r| r.chattering_rpm_per_s);
    let sat = worst(&|r| r.saturated_pct);
    let relief: f64 = results
        .iter()
        .zip(relief_bar)
        .map(|(r, &relief)| {
            let over = r.peak_pressure_bar - (relief - RELIEF_MARGIN_BAR);
            if over >= 0.0 { RELIEF_DEG + over } else { 0.0 }
        })
        .sum();
    let j = rms + CHATTER_DEG_PER_10K * chatter / 1e4 + SATURATION_DEG_PER_PCT * sat + relief;
    if j.is_finite() {
        (j, rms)
    } else {
        (FAILED, rms)
    }
}

/// Runs `scenarios` with `controller.kind = controller`, then `overrides` (`--set`), then the
/// candidate's `gains` (`key=value`): the objective without rigs (the worst case).
pub fn evaluate(
    scenarios: &[Scenario],
    controller: &str,
    overrides: &[String],
    gains: &[String],
) -> Result<Evaluation, String> {
    evaluate_on(scenarios, controller, overrides, gains, &RigSpec::NONE)
}

/// As [`evaluate`] on `rigs.count` random rigs around each scenario ([`crate::rigs::draw`]:
/// the rig's overrides after `overrides`, before the gains); `rigs.count = 0` is [`evaluate`].
/// The runs go on the current rayon pool; their figures are kept in scenario then rig order,
/// so the result does not depend on the threads.
pub fn evaluate_on(
    scenarios: &[Scenario],
    controller: &str,
    overrides: &[String],
    gains: &[String],
    rigs: &RigSpec,
) -> Result<Evaluation, String> {
    let runs: Vec<(&Scenario, Vec<String>)> = scenarios
        .iter()
        .flat_map(|s| {
            let draws = if rigs.count == 0 {
                vec![Vec::new()]
            } else {
                rigs::draws(&s.profile, &s.name, rigs.seed, rigs.count)
            };
            draws.into_iter().map(move |d| (s, d))
        })
        .collect();
    let outcomes: Vec<Result<(ScenarioResult, f64), String>> = runs
        .par_iter()
        .map(|(s, rig)| {
            let mut sets = overrides.to_vec();
            sets.extend(rig.iter().cloned());
            sets.push(format!("controller.kind=\"{controller}\""));
            sets.extend(gains.iter().cloned());
            let loaded = Scenario::load_on(&s.path, s.default_base.as_deref(), &sets)
                .map_err(|e| e.to_string())?;
            let rows = run_batch(&loaded.profile).map_err(|e| format!("{}: {e}", s.name))?;
            Ok((
                figures(&loaded, &loaded.profile, &rows),
                loaded.profile.hydraulics.relief_bar,
            ))
        })
        .collect();
    let mut results = Vec::with_capacity(outcomes.len());
    let mut relief = Vec::with_capacity(outcomes.len());
    for o in outcomes {
        let (r, bar) = o?;
        results.push(r);
        relief.push(bar);
    }
    let q = (rigs.count > 0).then_some(rigs.quantile);
    let (objective, rms_term_deg) = score_with(&results, &relief, q);
    let (_, worst_rms_true_error_deg) = score(&results, &relief);
    Ok(Evaluation {
        objective,
        worst_rms_true_error_deg,
        rms_term_deg,
        results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(rms: f64, chatter: f64, sat: f64, peak: f64) -> ScenarioResult {
        ScenarioResult {
            scenario: "s".into(),
            controller: "smc".into(),
            reference: "r".into(),
            expect_follow: true,
            max_error_deg: 0.0,
            rms_error_deg: 0.0,
            max_true_error_deg: 0.0,
            rms_true_error_deg: rms,
            saturated_pct: sat,
            chattering_rpm_per_s: chatter,
            peak_pressure_bar: peak,
            energy_j: 0.0,
        }
    }

    #[test]
    fn the_objective_is_the_worst_case_plus_its_penalties() {
        // worst RMS 0.03, worst chattering 20,000 rpm/s, worst saturation 2 %, no relief
        let r = [
            result(0.02, 20_000.0, 0.0, 5.0),
            result(0.03, 10_000.0, 2.0, 9.0),
        ];
        let (j, rms) = score(&r, &[35.0, 35.0]);
        assert_eq!(rms, 0.03);
        let want = 0.03 + 0.002 * 2.0 + 0.001 * 2.0;
        assert!((j - want).abs() < 1e-15, "{j} vs {want}");
        // a chamber at 34.5 bar of a 35 bar relief: 1 deg + 0.5 deg
        let r = [result(0.02, 0.0, 0.0, 34.5)];
        let (j, _) = score(&r, &[35.0]);
        assert!((j - (0.02 + 1.5)).abs() < 1e-12, "{j}");
    }

    #[test]
    fn without_a_quantile_the_rms_term_is_the_worst_case_and_with_one_its_quantile() {
        let r: Vec<ScenarioResult> = (1..=10)
            .map(|i| result(0.01 * i as f64, 10_000.0, 0.0, 5.0))
            .collect();
        let relief = [35.0; 10];
        assert_eq!(score_with(&r, &relief, None), score(&r, &relief));
        assert_eq!(score(&r, &relief).1, 0.1);
        let (j, rms) = score_with(&r, &relief, Some(0.9));
        assert_eq!(rms, 0.09);
        assert!((j - (0.09 + 0.002)).abs() < 1e-15, "{j}");
        assert_eq!(score_with(&r, &relief, Some(1.0)), score(&r, &relief));
    }

    #[test]
    fn a_non_finite_figure_scores_as_failed() {
        let r = [result(f64::NAN, 0.0, 0.0, 5.0)];
        assert_eq!(score(&r, &[35.0]).0, FAILED);
        let r = [result(0.02, f64::INFINITY, 0.0, 5.0)];
        assert_eq!(score(&r, &[35.0]).0, FAILED);
    }
}
