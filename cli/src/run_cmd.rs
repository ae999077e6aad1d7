//! `polyknee run`: the profile's process graph, its outputs and its run directory.

use std::path::PathBuf;

use polyknee_common::profile::Profile;
use polyknee_supervisor::record::Summary;
use polyknee_supervisor::run::CsvReport;

use crate::args::RunArgs;
use crate::error::CliError;

pub fn load(args: &RunArgs) -> Result<Profile, CliError> {
    let mut sets = args.set.clone();
    if let Some(d) = args.duration {
        sets.push(format!("run.duration_s={d}"));
    }
    if args.forever {
        sets.push(format!(
            "run.duration_s={:?}",
            polyknee_common::profile::FOREVER
        ));
    }
    if args.lockstep {
        sets.push("run.lockstep=true".into());
    }
    if let Some(d) = &args.domain {
        sets.push(format!("run.domain=\"{d}\""));
    }
    if !args.inject.is_empty() {
        let list: Vec<String> = args.inject.iter().map(|i| format!("{i:?}")).collect();
        sets.push(format!("inject.faults=[{}]", list.join(",")));
    }
    let path = match &args.profile {
        Some(p) => Some(p.clone()),
        None => {
            let local = PathBuf::from("profiles/sim.toml");
            local.is_file().then_some(local)
        }
    };
    Ok(Profile::load(path.as_deref(), &sets)?)
}

/// Prints the summary table and writes `--summary`.
pub fn outputs(args: &RunArgs, summary: &Summary) -> Result<(), CliError> {
    println!("{}", summary.table());
    if let Some(p) = &args.summary {
        let json = serde_json::to_string_pretty(summary).map_err(CliError::tool)?;
        std::fs::write(p, json + "\n").map_err(CliError::write(p))?;
        println!("summary written to {}", p.display());
    }
    Ok(())
}

/// Reports the `--csv` file a run wrote (an error if a write failed).
pub fn csv_written(csv: Option<CsvReport>) -> Result<(), CliError> {
    let Some(c) = csv else {
        return Ok(());
    };
    match c.error {
        Some(e) => Err(CliError::Usage(format!(
            "cannot write `{}`: {e} (the first {} rows are in it)",
            c.path.display(),
            c.rows
        ))),
        None => {
            println!("{} rows written to {}", c.rows, c.path.display());
            Ok(())
        }
    }
}

/// The run directory of `profile` (recording, plot, summary, event log, profile, the
/// services' logs), unless the run is not recorded.
pub fn run_dir_of(args: &RunArgs, profile: &Profile) -> Result<Option<PathBuf>, CliError> {
    if !profile.recorder.enabled || args.no_record {
        return Ok(None);
    }
    let base = args
        .runs_dir
        .clone()
        .or_else(|| std::env::var_os("POLYKNEE_RUNS_DIR").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(&profile.recorder.dir));
    let mode = if profile.run.lockstep {
        "lockstep"
    } else {
        "rt"
    };
    let (dir, removed) = polyknee_supervisor::rundir::create(
        &base,
        &profile.name,
        mode,
        profile.recorder.max_total_mib,
    )
    .map_err(CliError::tool)?;
    for r in removed {
        tracing::info!(
            "removed old run {} (recorder.max_total_mib = {})",
            r.display(),
            profile.recorder.max_total_mib
        );
    }
    Ok(Some(dir))
}

pub fn cmd_run(args: &RunArgs) -> Result<(), CliError> {
    let profile = load(args)?;
    polyknee_supervisor::supervise::inject_guard::check(&profile, args.allow_inject_on_hardware)
        .map_err(CliError::tool)?;
    if let Some(d) = &args.domain {
        // the command line wins over the environment
        // SAFETY: single-threaded at this point; no other thread reads the environment.
        unsafe { std::env::set_var(polyknee_runtime::ipc::DOMAIN_ENV, d) };
    }
    let run_dir = run_dir_of(args, &profile)?;
    let work_dir = match (&args.work_dir, &run_dir) {
        (Some(w), _) => w.clone(),
        (None, Some(d)) => d.clone(),
        (None, None) => std::env::temp_dir().join(format!("polyknee-run-{}", std::process::id())),
    };
    let opts = polyknee_supervisor::run::RunOptions {
        profile,
        work_dir: work_dir.clone(),
        progress: !args.quiet,
        record: run_dir
            .as_ref()
            .map(|d| d.join(polyknee_supervisor::replay::MCAP_NAME)),
        csv: args.csv.clone(),
        keep_rows: false,
    };
    let out = polyknee_supervisor::run::run(&opts)?;
    for e in &out.events {
        tracing::info!("{e}");
    }
    outputs(args, &out.summary)?;
    if let Some(dir) = &run_dir {
        // the run is over: a full or read-only run directory loses these files, not the run
        let kept = |path: std::path::PathBuf, text: String| {
            if let Err(e) = std::fs::write(&path, text) {
                let _ = std::fs::remove_file(&path);
                eprintln!(
                    "polyknee: cannot write `{}`: {e}; free space on its file system (the summary above and the log on stderr have the same)",
                    path.display()
                );
            }
        };
        let json = serde_json::to_string_pretty(&out.summary).map_err(CliError::tool)?;
        kept(dir.join("summary.json"), json + "\n");
        kept(dir.join("events.log"), out.events.join("\n") + "\n");
        let mcap = dir.join(polyknee_supervisor::replay::MCAP_NAME);
        println!("recording   {}", mcap.display());
        if opts.profile.recorder.plot {
            end_of_run_plot(&opts, dir);
        }
        println!("run dir     {}", dir.display());
    } else if opts.profile.recorder.plot && !args.quiet {
        println!("plot        none (no recording: the plot is drawn from the recording)");
    }
    if args.work_dir.is_none() && run_dir.is_none() {
        let _ = std::fs::remove_dir_all(&work_dir);
    }
    csv_written(out.csv)
}

/// The end-of-run plot, `plot.png` in the run directory: `polyknee plot` reads the recording
/// back in a process of its own (the run's memory does not grow with its length; a failed plot
/// does not fail the run). A run until stopped is not plotted at its end.
pub fn end_of_run_plot(opts: &polyknee_supervisor::run::RunOptions, dir: &std::path::Path) {
    if opts.profile.run.forever() {
        println!(
            "plot        none (a run until stopped is not plotted at its end; `polyknee plot {}` draws it)",
            dir.display()
        );
        return;
    }
    let png = dir.join("plot.png");
    let plot = std::env::current_exe().map(std::process::Command::new);
    let out = plot.and_then(|mut c| {
        c.arg("plot")
            .arg(dir)
            .arg("--out")
            .arg(&png)
            .arg("--profile")
            .arg(
                opts.work_dir
                    .join(polyknee_supervisor::replay::PROFILE_NAME),
            )
            .stdin(std::process::Stdio::null())
            .output()
    });
    match out {
        Ok(o) if o.status.success() => println!("plot        {}", png.display()),
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            let why = err.lines().last().unwrap_or("no message").trim();
            eprintln!("polyknee: no plot ({}): {why}", o.status);
        }
        Err(e) => eprintln!("polyknee: no plot: cannot start `polyknee plot`: {e}"),
    }
}
