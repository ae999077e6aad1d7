//! `polyknee`: run, batch, clean. See the crate documentation.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use polyknee_common::profile::Profile;
use polyknee_supervisor::record::{RunFacts, Summary, write_csv};
use polyknee_supervisor::run::CsvReport;

#[derive(Parser)]
#[command(
    name = "polyknee",
    version,
    about = "Control stack for the polycentric knee exoskeleton with an EHA"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start the profile's process graph, run it, stop it and report (the default command).
    Run(RunArgs),
    /// Run the same cores in one process, no IPC (fast; identical to --lockstep); with
    /// `--scenarios DIR`, every scenario × controller on all cores, and a table.
    Batch(BatchArgs),
    /// Search a controller's gains (CMA-ES) for the best worst case over a scenario library;
    /// writes a profile overlay with the gains and their provenance.
    Tune(TuneArgs),
    /// A long real-time run with recording: deadline misses per million, every process's
    /// memory at start and end, the recording checked tick by tick, tracking at start and end;
    /// `--stress N` adds N CPU-hog threads.
    Soak(SoakArgs),
    /// Arm the running graph of a domain (profiles with `run.arming = "manual"`).
    Arm {
        /// Domain (iceoryx2 prefix); default: POLYKNEE_DOMAIN or the default profile's.
        #[arg(long)]
        domain: Option<String>,
    },
    /// Disarm it: the motor holds.
    Disarm {
        /// Domain (iceoryx2 prefix); default: POLYKNEE_DOMAIN or the default profile's.
        #[arg(long)]
        domain: Option<String>,
    },
    /// End the run of a domain as SIGTERM to `polyknee run` does (the motor holds and disables,
    /// the summary is written); waits until its supervisor has left.
    Stop {
        /// Domain (iceoryx2 prefix); default: POLYKNEE_DOMAIN or the default profile's.
        #[arg(long)]
        domain: Option<String>,
    },
    /// Benchmarks that print their figures.
    Bench {
        #[command(subcommand)]
        which: polyknee_bench::BenchCmd,
    },
    /// Draw a recording (run directory, .mcap or .csv) as a PNG: tracking and error (like the
    /// paper's Fig. 12), motor speed with its limit, chamber pressures.
    Plot(polyknee_plot::PlotArgs),
    /// The frequency-response experiment (the paper's Fig. 13): gain and phase per frequency,
    /// the −3 dB frequency, a table, CSV and a Bode PNG.
    Sweep(polyknee_sweep::SweepArgs),
    /// Live terminal view of a running graph: per topic rate, sample age, latency, misses; per
    /// service liveness, restarts, state (`--once` prints one frame as text).
    Top(polyknee_top::TopArgs),
    /// Replay regression: feed one service's core the inputs recorded in a run directory,
    /// tick by tick, and compare its outputs with the recorded ones (exit 0: nothing differs,
    /// 1: something does, 2: bad input).
    Replay(polyknee_supervisor::regress::ReplayArgs),
    /// Write the systemd units that run a profile on the board (`polyknee.service` with the
    /// watchdog, the CAN bring-up, the user): see docs/DEPLOY.md.
    Units(polyknee_supervisor::units::UnitsArgs),
    /// Remove the shared memory and files a crashed run left in a domain.
    Clean {
        /// Domain (iceoryx2 prefix); default: the default profile's, or POLYKNEE_DOMAIN.
        #[arg(long)]
        domain: Option<String>,
    },
}

#[derive(Args, Default)]
struct RunArgs {
    /// Profile file (TOML); default: profiles/sim.toml, the paper's experiment in simulation.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Run length, s (overrides run.duration_s).
    #[arg(long, conflicts_with = "forever")]
    duration: Option<f64>,
    /// Run until SIGTERM, SIGINT or `polyknee stop` (run.duration_s = "forever").
    #[arg(long)]
    forever: bool,
    /// Deterministic lockstep instead of real time.
    #[arg(long)]
    lockstep: bool,
    /// Override a profile value, e.g. --set controller.kind=pid (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Inject a fault, SERVICE:KIND@SECONDS: controller:nan@5, encoder:freeze@3, encoder:spike@4
    /// (repeatable; never active unless asked).
    #[arg(
        long = "inject",
        value_name = "SERVICE:KIND@SECONDS",
        value_parser = polyknee_common::profile::parse_inject_arg
    )]
    inject: Vec<String>,
    /// Allow `--inject` (or the profile's `inject.faults`) on a profile with hardware backends
    /// (an EPOS4 on SocketCAN, an AMT203-V on spidev): refused without it.
    #[arg(long)]
    allow_inject_on_hardware: bool,
    /// Write the summary as JSON.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Write the sampled signals as CSV (one row per control period).
    #[arg(long)]
    csv: Option<PathBuf>,
    /// iceoryx2 domain (overrides run.domain and POLYKNEE_DOMAIN).
    #[arg(long)]
    domain: Option<String>,
    /// Directory for the services' logs and the resolved profile (default: a temp dir).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// No progress line.
    #[arg(long, short)]
    quiet: bool,
    /// Do not record (no recorder process, no run directory).
    #[arg(long)]
    no_record: bool,
    /// Base directory of the run directories (overrides recorder.dir and POLYKNEE_RUNS_DIR).
    #[arg(long)]
    runs_dir: Option<PathBuf>,
}

#[derive(Args)]
struct SoakArgs {
    /// Length of the run, s.
    #[arg(long, default_value_t = 3600.0)]
    duration: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000)]
    rate: u64,
    /// CPU-hog threads running beside the graph for the whole run (0: none).
    #[arg(long, default_value_t = 0)]
    stress: usize,
    /// Length of the tracking windows at the start (after run.settle_s) and at the end, s.
    #[arg(long, default_value_t = 60.0)]
    window: f64,
    /// Directory for the recording (soak.mcap) and the services' logs (work/); kept.
    #[arg(long, value_name = "DIR")]
    dir: Option<PathBuf>,
    /// Profile file (TOML); profiles/sim.toml if present, else the built-in default.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Override a profile value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct TuneArgs {
    /// The controller whose gains are searched: smc, pid or eso-smc.
    #[arg(long)]
    controller: String,
    /// The scenario directory (scenarios/): the worst case is taken over the scenarios expected
    /// to follow; the others are reported.
    #[arg(long, value_name = "DIR", default_value = "scenarios")]
    scenarios: PathBuf,
    /// Most candidate gain sets to evaluate (rounded up to whole generations of the optimiser).
    #[arg(long, default_value_t = 200)]
    budget: usize,
    /// The optimiser's seed (the same seed, the same file).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the tuned profile overlay here (TOML).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Override a profile value in every scenario run, e.g. --set run.duration_s=20 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// No progress line.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Args, Default)]
struct BatchArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Run every scenario file (`*.toml`) of this directory (scenarios/) instead of one
    /// profile; `--set` and `--duration` apply to each.
    #[arg(long, value_name = "DIR")]
    scenarios: Option<PathBuf>,
    /// With --scenarios: the controllers to run each scenario with, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "smc,pid")]
    controllers: Vec<String>,
    /// With --scenarios: write the results as JSON (the same inputs give the same file).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// With --scenarios: draw max and RMS error per scenario and controller side by side (PNG).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// With --scenarios: worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
}

fn load(args: &RunArgs) -> Result<Profile, String> {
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
    Profile::load(path.as_deref(), &sets).map_err(|e| e.to_string())
}

/// Prints the summary table and writes `--summary`.
fn outputs(args: &RunArgs, summary: &Summary) -> Result<(), String> {
    println!("{}", summary.table());
    if let Some(p) = &args.summary {
        let json = serde_json::to_string_pretty(summary).map_err(|e| e.to_string())?;
        std::fs::write(p, json + "\n")
            .map_err(|e| format!("cannot write `{}`: {e}", p.display()))?;
        println!("summary written to {}", p.display());
    }
    Ok(())
}

/// Reports the `--csv` file a run wrote (an error if a write failed).
fn csv_written(csv: Option<CsvReport>) -> Result<(), String> {
    let Some(c) = csv else {
        return Ok(());
    };
    match c.error {
        Some(e) => Err(format!(
            "cannot write `{}`: {e} (the first {} rows are in it)",
            c.path.display(),
            c.rows
        )),
        None => {
            println!("{} rows written to {}", c.rows, c.path.display());
            Ok(())
        }
    }
}

/// The run directory of `profile` (recording, plot, summary, event log, profile, the
/// services' logs), unless the run is not recorded.
fn run_dir_of(args: &RunArgs, profile: &Profile) -> Result<Option<PathBuf>, String> {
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
    .map_err(|e| e.to_string())?;
    for r in removed {
        tracing::info!(
            "removed old run {} (recorder.max_total_mib = {})",
            r.display(),
            profile.recorder.max_total_mib
        );
    }
    Ok(Some(dir))
}

fn cmd_run(args: &RunArgs) -> Result<(), String> {
    let profile = load(args)?;
    polyknee_supervisor::supervise::inject_guard::check(&profile, args.allow_inject_on_hardware)
        .map_err(|e| e.to_string())?;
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
    let out = polyknee_supervisor::run::run(&opts).map_err(|e| e.to_string())?;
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
        let json = serde_json::to_string_pretty(&out.summary).map_err(|e| e.to_string())?;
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
fn end_of_run_plot(opts: &polyknee_supervisor::run::RunOptions, dir: &std::path::Path) {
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

/// Runs `profile` through the multi-process lockstep graph in a private domain (no recording);
/// returns its rows (the sweep's cross-check).
fn lockstep_rows(
    profile: &Profile,
) -> Result<Vec<polyknee_supervisor::record::Row>, polyknee_supervisor::run::RunError> {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let domain = format!("sweep{}_{n}", std::process::id());
    let mut p = profile.clone();
    p.run.lockstep = true;
    p.run.domain = domain.clone();
    // SAFETY: the sweep's checks run one after another on this thread; nothing else reads it.
    unsafe { std::env::set_var(polyknee_runtime::ipc::DOMAIN_ENV, &domain) };
    let work = std::env::temp_dir().join(format!("polyknee-{domain}"));
    let opts = polyknee_supervisor::run::RunOptions {
        profile: p,
        work_dir: work.clone(),
        progress: false,
        record: None,
        csv: None,
        // bounded by the sweep's length
        keep_rows: true,
    };
    let out = polyknee_supervisor::run::run(&opts);
    let _ = std::fs::remove_dir_all(&work);
    out.map(|o| o.rows)
}

/// `--set` overrides of the command line that apply to every scenario.
fn scenario_sets(args: &RunArgs) -> Vec<String> {
    let mut sets = args.set.clone();
    if let Some(d) = args.duration {
        sets.push(format!("run.duration_s={d}"));
    }
    sets
}

fn cmd_batch_scenarios(a: &BatchArgs, dir: &std::path::Path) -> Result<(), String> {
    use polyknee_supervisor::scenarios;
    use std::io::{IsTerminal, Write};
    let sets = scenario_sets(&a.run);
    let list =
        polyknee_common::profile::Scenario::load_dir_on(dir, a.run.profile.as_deref(), &sets)
            .map_err(|e| e.to_string())?;
    let jobs = scenarios::jobs(&list, &a.controllers, &sets)?;
    if let Some(j) = jobs.iter().find(|j| j.profile.run.forever()) {
        return Err(format!(
            "scenario `{}` runs forever: give it a run.duration_s, or --duration SECONDS",
            j.scenario.path.display()
        ));
    }
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = !a.run.quiet && std::io::stderr().is_terminal();
    let progress = |done: usize, total: usize| {
        if bar {
            let w = 30;
            let filled = done * w / total.max(1);
            let mut e = std::io::stderr();
            let _ = write!(
                e,
                "\r[{}{}] {done}/{total} runs",
                "#".repeat(filled),
                " ".repeat(w - filled)
            );
            let _ = e.flush();
        }
    };
    let t0 = std::time::Instant::now();
    let out = scenarios::run_jobs(&jobs, threads, &progress).map_err(|e| e.to_string())?;
    let wall = t0.elapsed().as_secs_f64();
    if bar {
        eprintln!();
    }
    let results: Vec<_> = out.iter().map(|(r, _)| r.clone()).collect();
    print!("{}", scenarios::table(&results));
    let sum: f64 = out.iter().map(|(_, w)| w).sum();
    println!(
        "{} runs on {threads} threads in {wall:.2} s wall (the runs one by one: {sum:.2} s)",
        out.len()
    );
    if let Some(p) = &a.json {
        let json = serde_json::to_string_pretty(&results).map_err(|e| e.to_string())?;
        std::fs::write(p, json + "\n")
            .map_err(|e| format!("cannot write `{}`: {e}", p.display()))?;
        println!("results written to {}", p.display());
    }
    if let Some(p) = &a.run.csv {
        std::fs::write(p, scenarios::csv(&results))
            .map_err(|e| format!("cannot write `{}`: {e}", p.display()))?;
        println!("results written to {}", p.display());
    }
    if let Some(p) = &a.plot {
        scenarios::plot(&results, p)?;
        println!("plot written to {}", p.display());
    }
    Ok(())
}

fn cmd_soak(a: &SoakArgs) -> Result<(), String> {
    use polyknee_supervisor::soak;
    if !(a.duration.is_finite() && a.duration > 0.0) {
        return Err(format!(
            "--duration {}: give the soak's length in seconds > 0, e.g. --duration 3600",
            a.duration
        ));
    }
    if !(a.window.is_finite() && a.window > 0.0 && a.window <= a.duration) {
        return Err(format!(
            "--window {}: give a tracking window in seconds > 0 and ≤ --duration, e.g. --window 60",
            a.window
        ));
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
    .map_err(|e| e.to_string())?;
    if a.json {
        println!("{}", serde_json::to_string(&r).map_err(|e| e.to_string())?);
    } else {
        print!("{}", soak::table(&r));
        println!("recording and logs in {}", dir.display());
    }
    Ok(())
}

fn cmd_tune(a: &TuneArgs) -> Result<(), String> {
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
    let r = tune::tune(&opts, &stop, &progress).map_err(|e| e.to_string())?;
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
        "objective {:.5} deg (default {:.5}); worst-case true RMS error {:.5} deg (default {:.5})",
        r.best.objective,
        r.defaults.objective,
        r.best.worst_rms_true_error_deg,
        r.defaults.worst_rms_true_error_deg
    );
    let mut all = r.best.results.clone();
    all.extend(r.reported.iter().cloned());
    print!("{}", scenarios::table(&all));
    if let Some(p) = &a.out {
        let text = tune::overlay::render(&r)?;
        std::fs::write(p, text).map_err(|e| format!("cannot write `{}`: {e}", p.display()))?;
        println!("tuned profile overlay written to {}", p.display());
    }
    Ok(())
}

fn cmd_batch(a: &BatchArgs) -> Result<(), String> {
    if let Some(dir) = &a.scenarios {
        return cmd_batch_scenarios(a, dir);
    }
    if a.json.is_some() || a.plot.is_some() {
        return Err(
            "--json and --plot go with --scenarios DIR (one profile: --summary, `polyknee plot`)"
                .into(),
        );
    }
    let args = &a.run;
    let profile = load(args)?;
    if profile.run.forever() {
        return Err(
            "`polyknee batch` runs a bounded time: give `--duration SECONDS` (or a number for run.duration_s), or use `polyknee run --forever`"
                .into(),
        );
    }
    let t0 = std::time::Instant::now();
    let rows = polyknee_supervisor::batch::run_batch(&profile).map_err(|e| e.to_string())?;
    let facts = RunFacts {
        mode: "batch".into(),
        wall_s: t0.elapsed().as_secs_f64(),
        ..RunFacts::default()
    };
    let summary = Summary::new(&profile, &rows, facts);
    outputs(args, &summary)?;
    let csv = match &args.csv {
        Some(p) => {
            write_csv(p, &rows).map_err(|e| format!("cannot write `{}`: {e}", p.display()))?;
            Some(CsvReport {
                path: p.clone(),
                rows: rows.len(),
                error: None,
            })
        }
        None => None,
    };
    csv_written(csv)
}

fn domain_name(domain: Option<String>) -> String {
    match domain {
        Some(d) => d,
        None => std::env::var(polyknee_runtime::ipc::DOMAIN_ENV)
            .unwrap_or_else(|_| polyknee_common::profile::RunConfig::default().domain),
    }
}

fn cmd_arm(domain: Option<String>, arm: bool) -> Result<(), String> {
    let prefix = domain_name(domain);
    polyknee_runtime::ipc::init_iceoryx_logging();
    let d = polyknee_runtime::ipc::Domain::new(&prefix).map_err(|e| e.to_string())?;
    if polyknee_supervisor::run::alive_nodes(&d).is_none() {
        return Err(format!(
            "domain `{prefix}` has no running graph; start one with `polyknee run` (or pass --domain)"
        ));
    }
    let node = d.node("polyknee-arm").map_err(|e| e.to_string())?;
    let mut p = d
        .publisher(&node, &polyknee_common::topics::ARM)
        .map_err(|e| e.to_string())?;
    // the supervisor's subscriber may connect a moment after our publisher appears
    for _ in 0..5 {
        p.publish(polyknee_common::msg::ArmRequest {
            arm: u32::from(arm),
            ..Default::default()
        })
        .map_err(|e| e.to_string())?;
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    println!(
        "domain `{prefix}`: {} requested",
        if arm { "arm" } else { "disarm" }
    );
    Ok(())
}

/// The node name of `polyknee run`'s supervisor.
const SUPERVISOR_NODE: &str = "polyknee-supervisor";

/// `polyknee stop`: a [`polyknee_common::msg::StopRequest`] to the supervisor of the domain,
/// then waits (up to 30 s) until the supervisor's node has left it.
fn cmd_stop(domain: Option<String>) -> Result<(), String> {
    use std::time::{Duration, Instant};
    let prefix = domain_name(domain);
    polyknee_runtime::ipc::init_iceoryx_logging();
    let d = polyknee_runtime::ipc::Domain::new(&prefix).map_err(|e| e.to_string())?;
    let supervised = |d: &polyknee_runtime::ipc::Domain| {
        d.live_nodes().iter().any(|(_, n)| n == SUPERVISOR_NODE)
    };
    if !supervised(&d) {
        let running = polyknee_supervisor::run::alive_nodes(&d)
            .map_or(String::new(), |a| format!(" (running: {a})"));
        return Err(format!(
            "domain `{prefix}` has no `polyknee run`{running}; pass the run's --domain"
        ));
    }
    {
        let node = d.node("polyknee-stop").map_err(|e| e.to_string())?;
        let mut p = d
            .publisher(&node, &polyknee_common::topics::STOP)
            .map_err(|e| e.to_string())?;
        // the supervisor's subscriber may connect a moment after our publisher appears
        for _ in 0..5 {
            p.publish(polyknee_common::msg::StopRequest {
                pid: std::process::id(),
                ..Default::default()
            })
            .map_err(|e| e.to_string())?;
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    println!("domain `{prefix}`: stop requested");
    let t0 = Instant::now();
    while supervised(&d) {
        if t0.elapsed() > Duration::from_secs(30) {
            return Err(format!(
                "domain `{prefix}`: the supervisor is still running 30 s after the stop request; see its log"
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    println!("domain `{prefix}`: the run has ended");
    Ok(())
}

fn cmd_clean(domain: Option<String>) -> Result<(), String> {
    let prefix = domain_name(domain);
    let d = polyknee_runtime::ipc::Domain::new(&prefix).map_err(|e| e.to_string())?;
    let dead = d.cleanup_dead_nodes();
    if let Some(alive) = polyknee_supervisor::run::alive_nodes(&d) {
        return Err(format!(
            "domain `{prefix}` has running processes ({alive}); cleaned {} dead node(s) only; stop the run first to remove the rest",
            dead.len()
        ));
    }
    let files = d.files();
    let n = d.remove_files();
    println!(
        "domain `{prefix}`: cleaned {} dead node(s), removed {n} of {} file(s)",
        dead.len(),
        files.len()
    );
    Ok(())
}

/// `polyknee plot`: a CSV, or a recording (run directory or .mcap) read back into rows.
fn cmd_plot(a: &polyknee_plot::PlotArgs) -> Result<(), String> {
    let read = |p: &std::path::Path| -> Result<
        Vec<polyknee_supervisor::record::Row>,
        Box<dyn std::error::Error + Send + Sync>,
    > {
        let r = polyknee_supervisor::replay::load(p)?;
        for cut in &r.cuts {
            eprintln!("polyknee: {cut}");
        }
        if r.truncated {
            eprintln!(
                "polyknee: plotting the {} rows recovered (up to the last complete chunk of each cut file)",
                r.rows.len()
            );
        }
        Ok(r.rows)
    };
    let png = polyknee_plot::plot_main(a, Some(&read)).map_err(|e| e.to_string())?;
    println!("plot written to {}", png.display());
    Ok(())
}

/// The graph `polyknee bench faults` injects its faults into: `profile` in real time, the
/// services' pid files and logs in `work_dir`, no recording.
fn bench_graph(
    profile: &Profile,
    work_dir: &std::path::Path,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let opts = polyknee_supervisor::run::RunOptions {
        profile: profile.clone(),
        work_dir: work_dir.to_path_buf(),
        progress: false,
        record: None,
        csv: None,
        keep_rows: false,
    };
    polyknee_supervisor::run::run(&opts)?;
    Ok(())
}

fn main() -> ExitCode {
    polyknee_runtime::service::init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        None => cmd_run(&RunArgs::default()),
        Some(Cmd::Run(a)) => cmd_run(&a),
        Some(Cmd::Batch(a)) => cmd_batch(&a),
        Some(Cmd::Tune(a)) => cmd_tune(&a),
        Some(Cmd::Soak(a)) => cmd_soak(&a),
        Some(Cmd::Clean { domain }) => cmd_clean(domain),
        // its own exit status: 1 when outputs differ, 2 on bad input
        Some(Cmd::Replay(a)) => return polyknee_supervisor::regress::replay_main(&a),
        Some(Cmd::Units(a)) => {
            polyknee_supervisor::units::units_main(&a).map_err(|e| e.to_string())
        }
        Some(Cmd::Top(a)) => polyknee_top::run_top(&a).map_err(|e| e.to_string()),
        Some(Cmd::Plot(a)) => cmd_plot(&a),
        Some(Cmd::Sweep(a)) => {
            let batch = |p: &Profile| {
                polyknee_supervisor::batch::run_batch(p).map_err(polyknee_sweep::RunnerError::from)
            };
            let lockstep =
                |p: &Profile| lockstep_rows(p).map_err(polyknee_sweep::RunnerError::from);
            polyknee_sweep::sweep_main(&a, &batch, Some(&lockstep))
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
        Some(Cmd::Arm { domain }) => cmd_arm(domain, true),
        Some(Cmd::Disarm { domain }) => cmd_arm(domain, false),
        Some(Cmd::Stop { domain }) => cmd_stop(domain),
        Some(Cmd::Bench { which }) => {
            polyknee_bench::run(&which, &bench_graph).map_err(|e| e.to_string())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("polyknee: {e}");
            ExitCode::from(2)
        }
    }
}
