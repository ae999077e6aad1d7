//! `polyknee soak` and `polyknee tune`: the long runs.

use crate::args::{RunArgs, SoakArgs, TuneArgs};
use crate::error::CliError;
use crate::run_cmd::load;

pub fn cmd_soak(a: &SoakArgs) -> Result<(), CliError> {
    use polyknee_supervisor::soak;
    if !(a.duration.is_finite() && a.duration > 0.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: give the soak's length in seconds > 0, e.g. --duration 3600",
            a.duration
        )));
    }
    if !(a.window.is_finite() && a.window > 0.0 && a.window <= a.duration) {
        return Err(CliError::Usage(format!(
            "--window {}: give a tracking window in seconds > 0 and ≤ --duration, e.g. --window 60",
            a.window
        )));
    }
    let domain = std::env::var(polyknee_runtime::ipc::DOMAIN_ENV)
        .unwrap_or_else(|_| format!("soak{}", std::process::id()));
    let mut sets = a.set.clone();
    sets.push(format!("run.duration_s={:?}", a.duration));
    sets.push(format!("run.rate_hz={}", a.rate));
    sets.push("run.lockstep=false".into());
    sets.push(format!("run.domain=\"{domain}\""));
    let args = RunArgs {
        profile: a.profile.clone(),
        set: sets,
        ..RunArgs::default()
    };
    let profile = load(&args)?;
    let dir = a.dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("polyknee-soak-{}", std::process::id()))
    });
    let r = soak::soak(&soak::SoakOptions {
        profile,
        stress_threads: a.stress,
        window_s: a.window,
        dir: dir.clone(),
        progress: !a.quiet,
    })
    .map_err(CliError::tool)?;
    if a.json {
        println!("{}", serde_json::to_string(&r).map_err(CliError::tool)?);
    } else {
        print!("{}", soak::table(&r));
        println!("recording and logs in {}", dir.display());
    }
    Ok(())
}

pub fn cmd_tune(a: &TuneArgs) -> Result<(), CliError> {
    use polyknee_supervisor::{scenarios, tune};
    use std::io::{IsTerminal, Write};
    polyknee_runtime::signals::install();
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let opts = tune::TuneOptions {
        controller: a.controller.clone(),
        scenarios_dir: a.scenarios.clone(),
        budget: a.budget,
        seed: a.seed,
        threads,
        overrides: a.set.clone(),
        rigs: a.rigs,
        rig_seed: a.rig_seed,
        quantile: a.quantile,
        validation: a.validation.clone(),
        check_rigs: a.check_rigs,
    };
    let bar = !a.quiet && std::io::stderr().is_terminal();
    let progress = |p: tune::Progress| {
        if bar {
            let left = p.budget.saturating_sub(p.evaluations) as f64;
            let eta = p.elapsed_s / (p.evaluations.max(1) as f64) * left;
            let mut e = std::io::stderr();
            let _ = write!(
                e,
                "\r{}/{} evaluations, best objective {:.5} deg, ETA {eta:.0} s (Ctrl-C: stop and keep the best)   ",
                p.evaluations, p.budget, p.best
            );
            let _ = e.flush();
        }
    };
    let stop = polyknee_runtime::signals::stop_requested;
    let r = tune::tune(&opts, &stop, &progress).map_err(CliError::tool)?;
    if bar {
        eprintln!();
    }
    if r.stopped_early {
        println!(
            "stopped after {} evaluations: the best so far is kept",
            r.evaluations
        );
    }
    println!(
        "{} evaluations of {} gains over {} scenarios ({} reported only), {}",
        r.evaluations,
        r.gains.len(),
        r.scenarios.len(),
        r.reported_only.len(),
        r.optimiser
    );
    println!("{:<40} {:>14} {:>14}", "gain", "default", "tuned");
    for ((k, d), (_, t)) in r.default_gains.iter().zip(&r.gains) {
        println!("{k:<40} {d:>14.6} {t:>14.6}");
    }
    println!(
        "objective {:.5} deg (default {:.5}){}",
        r.best.objective,
        r.defaults.objective,
        if r.options.rigs == 0 {
            String::new()
        } else {
            format!(
                " on {} rigs per scenario (seed {}), RMS term the {} quantile {:.5} deg (default {:.5})",
                r.options.rigs,
                r.options.rig_seed,
                r.options.quantile,
                r.best.rms_term_deg,
                r.defaults.rms_term_deg
            )
        }
    );
    let mut all = r.nominal.results.clone();
    all.extend(r.reported.iter().cloned());
    print!("{}", scenarios::table(&all));
    if !r.validation_results.is_empty() {
        println!("validation set (never searched):");
        print!("{}", scenarios::table(&r.validation_results));
    }
    print!("{}", generalisation_table(&r));
    if let Some(p) = &a.out {
        let text = tune::overlay::render(&r)?;
        std::fs::write(p, text).map_err(CliError::write(p))?;
        println!("tuned profile overlay written to {}", p.display());
    }
    Ok(())
}

/// The tuning-set, validation-set and random-rig figures side by side.
fn generalisation_table(r: &polyknee_supervisor::tune::TuneReport) -> String {
    let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:.5}"));
    let validation = match &r.validation_dir {
        Some(d) => format!(
            "validation worst true RMS [deg] ({}, {} scenarios)",
            d.display(),
            r.validation_scenarios.len()
        ),
        None => "validation worst true RMS [deg] (no --validation DIR)".to_string(),
    };
    let check = format!(
        "random rigs p90 true RMS [deg] ({} rigs, seed {})",
        r.options.check_rigs,
        r.options.check_rig_seed()
    );
    let rows = [
        ("tuning set worst true RMS [deg]".to_string(), r.tuning_set),
        (validation, r.validation),
        (check, r.check),
    ];
    let w = rows
        .iter()
        .map(|(n, _)| n.chars().count())
        .max()
        .unwrap_or(0);
    let mut s = format!("{:<w$} {:>10} {:>10}\n", "", "tuned", "default");
    for (name, v) in rows {
        s.push_str(&format!(
            "{name:<w$} {:>10} {:>10}\n",
            f(v.tuned_deg),
            f(v.default_deg)
        ));
    }
    s
}
