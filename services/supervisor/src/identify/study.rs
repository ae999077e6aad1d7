//! `polyknee bench identify`: identify on seeded random "unknown rigs". Each rig's parameters
//! are drawn from documented ranges ([`RANGES`]), hidden in a profile, the excitation
//! experiment recorded through the five processes in lockstep (`run::run`, as
//! `polyknee run --lockstep`) with encoder noise on, identified from the recording alone, and
//! the estimates compared with the truth; the identified overlay's 30 s paper experiment
//! (`polyknee batch`) is compared with the hidden rig's own.

use std::path::PathBuf;

use polyknee_common::disturbance::noise::Noise;
use polyknee_common::profile::Profile;
use serde::Serialize;

use super::{IdentifyOptions, IdentifyReport, identify, overlay};

/// The ranges rigs are drawn from (uniform; the leakage factor log-uniform): the key, low,
/// high.
pub const RANGES: [(&str, f64, f64); 5] = [
    ("disturbance.drive.loaded_speed_limit_rpm", 4000.0, 5000.0),
    ("disturbance.wear.leakage_factor", 0.5, 4.0),
    ("disturbance.seal_friction.coulomb_n", 0.0, 60.0),
    ("disturbance.air.free_air_fraction", 0.0, 0.02),
    ("disturbance.gravity.mass_kg", 1.0, 8.0),
];
/// The identified key that answers each drawn one (the loaded limit is found as the motor's
/// speed limit).
const ANSWERS: [&str; 5] = [
    "motor.max_speed_rpm",
    "disturbance.wear.leakage_factor",
    "disturbance.seal_friction.coulomb_n",
    "disturbance.air.free_air_fraction",
    "disturbance.gravity.mass_kg",
];
/// The floor of each relative error's denominator (a truth near 0 is judged against it).
const FLOORS: [f64; 5] = [1.0, 0.1, 10.0, 0.002, 0.5];
/// Encoder noise of every rig, counts RMS.
const NOISE_COUNTS: f64 = 0.5;
/// The median, as `stats::percentile` takes it.
const Q50: f64 = 0.5;
/// The noise stream of the rigs.
const STREAM: u64 = 0x4944_454E_5449_4659; // "IDENTIFY"

/// What the study is asked.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    /// Rigs.
    pub rigs: usize,
    /// Their seed.
    pub seed: u64,
    /// Recording length, s.
    pub duration_s: f64,
    /// Where recordings go (a directory per rig).
    pub work: PathBuf,
    /// Worker threads of identify.
    pub threads: usize,
}

/// One rig's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct RigOutcome {
    /// Rig number.
    pub rig: usize,
    /// The drawn values, in [`RANGES`] order.
    pub truth: Vec<f64>,
    /// The estimates (`None`: reported not identifiable), in the same order.
    pub estimate: Vec<Option<f64>>,
    /// |estimate − truth| / max(truth, floor), in the same order.
    pub relative_error: Vec<Option<f64>>,
    /// Validation fit of the knee angle, %.
    pub validation_fit_knee_pct: f64,
    /// Wall time of identify, s.
    pub identify_s: f64,
    /// The hidden rig's 30 s experiment: max and RMS error, deg.
    pub hidden_max_rms_deg: (f64, f64),
    /// The identified overlay's: max and RMS error, deg.
    pub identified_max_rms_deg: (f64, f64),
}

/// The `--set` values of rig `i` of `seed`, with the drawn values.
pub fn draw(seed: u64, i: usize) -> (Vec<String>, Vec<f64>) {
    let mut rng = Noise::new(seed, STREAM.wrapping_add(i as u64));
    let vals: Vec<f64> = RANGES
        .iter()
        .map(|&(k, lo, hi)| {
            let u = rng.uniform();
            if k.ends_with("leakage_factor") {
                (lo.ln() + u * (hi.ln() - lo.ln())).exp()
            } else {
                lo + u * (hi - lo)
            }
        })
        .collect();
    let mut sets: Vec<String> = RANGES
        .iter()
        .zip(&vals)
        .map(|((k, _, _), v)| format!("{k}={v}"))
        .collect();
    sets.push(format!(
        "disturbance.seal_friction.breakaway_n={}",
        1.5 * vals[2]
    ));
    for part in ["wear", "seal_friction", "air", "gravity"] {
        sets.push(format!("disturbance.{part}.enabled=true"));
    }
    sets.push(format!("encoder.noise_counts={NOISE_COUNTS}"));
    (sets, vals)
}

/// The 30 s paper experiment of `profile` in batch: max and RMS measured error, deg.
fn experiment(profile: &Profile) -> Result<(f64, f64), String> {
    let rows = crate::batch::run_batch(profile).map_err(|e| e.to_string())?;
    let (max, rms, _, _) = polyknee_runlog::error_stats(&rows, profile.run.settle_s);
    Ok((max, rms))
}

/// Runs the study; `progress(done, total)` after each rig.
pub fn study(
    opts: &StudyOptions,
    progress: &dyn Fn(usize, usize),
) -> Result<Vec<RigOutcome>, String> {
    let mut out = Vec::with_capacity(opts.rigs);
    for i in 0..opts.rigs {
        let (sets, truth) = draw(opts.seed, i);
        let dir = opts.work.join(format!("rig-{i:03}"));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut rec = sets.clone();
        rec.extend([
            "planner.kind=excitation".to_string(),
            format!("run.duration_s={}", opts.duration_s),
            "run.lockstep=true".to_string(),
            format!("run.domain=idbench{}_{i}", std::process::id()),
        ]);
        let profile = Profile::load(None, &rec).map_err(|e| e.to_string())?;
        let run = crate::run::RunOptions {
            profile,
            work_dir: dir.clone(),
            progress: false,
            record: Some(dir.join(crate::replay::MCAP_NAME)),
            csv: None,
            keep_rows: false,
        };
        crate::run::run(&run).map_err(|e| format!("rig {i}: {e}"))?;
        let r = identify(
            &IdentifyOptions {
                input: dir.clone(),
                params: Vec::new(),
                prior: None,
                min_fit_pct: 0.0,
                threads: opts.threads,
            },
            &|| false,
            &|_, _, _| {},
        )
        .map_err(|e| format!("rig {i}: {e}"))?;
        out.push(outcome(i, &sets, truth, &r)?);
        progress(i + 1, opts.rigs);
    }
    Ok(out)
}

fn outcome(
    i: usize,
    sets: &[String],
    truth: Vec<f64>,
    r: &IdentifyReport,
) -> Result<RigOutcome, String> {
    let estimate: Vec<Option<f64>> = ANSWERS
        .iter()
        .map(|k| {
            r.parameters
                .iter()
                .find(|p| p.key == *k && p.identifiable)
                .map(|p| p.value)
        })
        .collect();
    let relative_error = estimate
        .iter()
        .zip(&truth)
        .zip(FLOORS)
        .map(|((e, t), f)| e.map(|e| (e - t).abs() / t.abs().max(f)))
        .collect();
    let hidden = Profile::load(None, sets).map_err(|e| e.to_string())?;
    let text = overlay::render(r, &format!("rig-{i}"))?;
    // the rig's own sensor settings beside the identified plant: the same encoder noise
    let noise = [format!("encoder.noise_counts={NOISE_COUNTS}")];
    let identified =
        Profile::from_toml_str(&text, "identified overlay", &noise).map_err(|e| e.to_string())?;
    Ok(RigOutcome {
        rig: i,
        truth,
        estimate,
        relative_error,
        validation_fit_knee_pct: r.validation.knee_pct.unwrap_or(f64::NAN),
        identify_s: r.elapsed_s,
        hidden_max_rms_deg: experiment(&hidden)?,
        identified_max_rms_deg: experiment(&identified)?,
    })
}

/// The table of a study: per parameter the median and worst relative error and how many
/// rigs it was identifiable on; the validation fit, identify's time and the prediction.
pub fn table(rigs: &[RigOutcome], seed: u64) -> String {
    use polyknee_common::stats::percentile_f64 as percentile;
    let n = rigs.len();
    let mut s = format!(
        "identify on {n} random rigs (seed {seed}), each a {}-key hidden rig recorded through the five processes (lockstep, encoder noise {NOISE_COUNTS} counts)\n\n",
        RANGES.len()
    );
    s.push_str("| parameter | drawn from | identifiable | median rel. error | worst rel. error |\n|---|---|---|---|---|\n");
    for (j, &(k, lo, hi)) in RANGES.iter().enumerate() {
        let mut errs: Vec<f64> = rigs.iter().filter_map(|r| r.relative_error[j]).collect();
        let med = percentile(&mut errs, Q50);
        let worst = errs.last().copied().unwrap_or(f64::NAN);
        s.push_str(&format!(
            "| {} | {k} {lo}..{hi} | {}/{n} | {:.1} % | {:.1} % |\n",
            ANSWERS[j],
            errs.len(),
            100.0 * med,
            100.0 * worst
        ));
    }
    let mut fit: Vec<f64> = rigs.iter().map(|r| r.validation_fit_knee_pct).collect();
    let mut t: Vec<f64> = rigs.iter().map(|r| r.identify_s).collect();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-9);
    let mut pmax: Vec<f64> = rigs
        .iter()
        .map(|r| rel(r.identified_max_rms_deg.0, r.hidden_max_rms_deg.0))
        .collect();
    let mut prms: Vec<f64> = rigs
        .iter()
        .map(|r| rel(r.identified_max_rms_deg.1, r.hidden_max_rms_deg.1))
        .collect();
    let (fit_med, t_med) = (percentile(&mut fit, Q50), percentile(&mut t, Q50));
    let (pmax_med, prms_med) = (percentile(&mut pmax, Q50), percentile(&mut prms, Q50));
    let last = |v: &[f64]| v.last().copied().unwrap_or(f64::NAN);
    let first = |v: &[f64]| v.first().copied().unwrap_or(f64::NAN);
    s.push_str(&format!(
        "\nvalidation fit of the knee angle: median {fit_med:.1} %, worst {:.1} %\n\
         identify's time: median {t_med:.1} s, max {:.1} s\n\
         30 s paper experiment, identified vs hidden: max error median {:.1} %, worst {:.1} %; RMS error median {:.1} %, worst {:.1} %\n",
        first(&fit),
        last(&t),
        100.0 * pmax_med,
        100.0 * last(&pmax),
        100.0 * prms_med,
        100.0 * last(&prms),
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigs_are_drawn_inside_their_ranges_and_the_same_for_a_seed() {
        for i in 0..50 {
            let (sets, v) = draw(7, i);
            assert_eq!(draw(7, i).1, v);
            for ((_, lo, hi), x) in RANGES.iter().zip(&v) {
                assert!((*lo..=*hi).contains(x), "{x} outside {lo}..{hi}");
            }
            assert!(Profile::load(None, &sets).is_ok(), "{sets:?}");
        }
        assert_ne!(draw(7, 0).1, draw(8, 0).1);
    }
}
