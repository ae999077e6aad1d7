//! `polyknee identify RUN_DIR`: the rig's plant from a recording (the supervisor's
//! `identify` module), a table or JSON, and the profile overlay.

use std::path::PathBuf;

use clap::Args;
use polyknee_supervisor::identify::{self, IdentifyOptions, IdentifyReport};

use crate::error::CliError;

#[derive(Args)]
pub struct IdentifyArgs {
    /// The run directory (or its run.mcap) of the recording: best the excitation experiment,
    /// `polyknee run --lockstep --duration 120 --set planner.kind=excitation`.
    pub run_dir: PathBuf,
    /// The parameters to estimate, comma-separated profile keys (default: all identifiable).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub params: Vec<String>,
    /// Write the identified profile overlay here (TOML).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write it even when a parameter is not identifiable (that one is left out) or the fit
    /// is under --min-fit.
    #[arg(long)]
    pub force: bool,
    /// The profile whose values are the priors (default: the built-in profile); the
    /// recording's own profile is never used for them.
    #[arg(long, value_name = "PROFILE")]
    pub prior: Option<PathBuf>,
    /// Validation fit of the knee angle below which the overlay is refused, %.
    #[arg(long, value_name = "PCT", default_value_t = identify::DEFAULT_MIN_FIT_PCT)]
    pub min_fit: f64,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress line.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn cmd_identify(a: &IdentifyArgs) -> Result<(), CliError> {
    use std::io::{IsTerminal, Write};
    polyknee_runtime::signals::install();
    if !(a.min_fit.is_finite() && a.min_fit <= 100.0) {
        return Err(CliError::Usage(format!(
            "--min-fit {}: a percentage up to 100, e.g. --min-fit 80",
            a.min_fit
        )));
    }
    let opts = IdentifyOptions {
        input: a.run_dir.clone(),
        params: a.params.clone(),
        prior: a.prior.clone(),
        min_fit_pct: a.min_fit,
        threads: a
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
    };
    let bar = !a.quiet && std::io::stderr().is_terminal();
    let progress = |stage: &str, n: usize, best: f64| {
        if bar {
            let mut e = std::io::stderr();
            let _ = write!(
                e,
                "\r{stage}: {n} evaluations, best cost {best:.4e} (Ctrl-C: stop and keep the best)   "
            );
            let _ = e.flush();
        }
    };
    let stop = polyknee_runtime::signals::stop_requested;
    let r = identify::identify(&opts, &stop, &progress).map_err(CliError::tool)?;
    if bar {
        eprintln!();
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::Usage(e.to_string()))?
        );
    } else {
        print!("{}", table(&r));
    }
    let Some(out) = &a.out else {
        return Ok(());
    };
    if let (Some(why), false) = (&r.refused, a.force) {
        return Err(CliError::Refused(format!(
            "{} not written: {why}",
            out.display()
        )));
    }
    let text = identify::overlay::render(&r, &identify::recording_name(&a.run_dir))?;
    std::fs::write(out, text).map_err(CliError::write(out))?;
    if !a.json {
        println!("identified profile overlay written to {}", out.display());
    }
    Ok(())
}

/// The report as a table.
fn table(r: &IdentifyReport) -> String {
    let pct = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:.1}"));
    let mut s = format!(
        "{}: {:.0} s fitted, {:.0} s validated, {} + {} segments, torque {}, transport delay {} periods\n",
        r.recording,
        r.training_s,
        r.validation_s,
        r.segments.0,
        r.segments.1,
        if r.torque_used {
            "used"
        } else {
            "not recorded"
        },
        r.transport_delay_periods
    );
    s.push_str(&format!(
        "{:<40} {:>14} {:>12} {:>12}  {}\n",
        "parameter", "estimate", "± sigma", "prior", "unit"
    ));
    for p in &r.parameters {
        if p.identifiable {
            s.push_str(&format!(
                "{:<40} {:>14.5} {:>12.5} {:>12.5}  {}\n",
                p.key, p.value, p.sigma, p.prior, p.unit
            ));
        } else {
            s.push_str(&format!(
                "{:<40} {:>14} {:>12} {:>12.5}  {}\n    not identifiable: {}\n",
                p.key, "-", "-", p.prior, p.unit, p.reason
            ));
        }
    }
    s.push_str(&format!(
        "fit [%]        knee   speed  torque\ntraining   {:>7} {:>7} {:>7}\nvalidation {:>7} {:>7} {:>7}\n",
        pct(r.training.knee_pct),
        pct(r.training.speed_pct),
        pct(r.training.torque_pct),
        pct(r.validation.knee_pct),
        pct(r.validation.speed_pct),
        pct(r.validation.torque_pct),
    ));
    s.push_str(&format!(
        "{} evaluations in {:.1} s, {}{}\n",
        r.evaluations,
        r.elapsed_s,
        r.optimiser,
        if r.stopped_early {
            " (stopped: the best so far)"
        } else {
            ""
        }
    ));
    if let Some(why) = &r.refused {
        s.push_str(&format!("overlay refused: {why}\n"));
    }
    s
}

#[derive(Args)]
pub struct BenchIdentifyArgs {
    /// Random rigs.
    #[arg(long, default_value_t = 20)]
    pub rigs: usize,
    /// Their seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Length of each rig's excitation recording, s.
    #[arg(long, default_value_t = 120.0)]
    pub duration: f64,
    /// Where the recordings go (default: a temporary directory, removed at the end).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// Print every rig's outcome as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn cmd_bench_identify(a: &BenchIdentifyArgs) -> Result<(), CliError> {
    use polyknee_supervisor::identify::study;
    if a.duration < identify::MIN_RECORDING_S {
        return Err(CliError::Usage(format!(
            "--duration {}: identify needs at least {} s, e.g. --duration 120",
            a.duration,
            identify::MIN_RECORDING_S
        )));
    }
    let (work, temporary) = match &a.work_dir {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("polyknee-bench-identify-{}", std::process::id())),
            true,
        ),
    };
    let opts = study::StudyOptions {
        rigs: a.rigs,
        seed: a.seed,
        duration_s: a.duration,
        work: work.clone(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let progress = |done: usize, total: usize| eprintln!("rig {done}/{total} identified");
    let r = study::study(&opts, &progress);
    if temporary {
        let _ = std::fs::remove_dir_all(&work);
    }
    let rigs = r.map_err(CliError::Usage)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rigs).map_err(|e| CliError::Usage(e.to_string()))?
        );
    } else {
        print!("{}", study::table(&rigs, a.seed));
    }
    Ok(())
}
