//! `polyknee batch`: the cores in one process, one profile or a scenario library.

use polyknee_supervisor::record::{RunFacts, Summary, write_csv};
use polyknee_supervisor::run::CsvReport;

use crate::args::{BatchArgs, RunArgs};
use crate::error::CliError;
use crate::run_cmd::{csv_written, load, outputs};

/// `--set` overrides of the command line that apply to every scenario.
pub fn scenario_sets(args: &RunArgs) -> Vec<String> {
    let mut sets = args.set.clone();
    if let Some(d) = args.duration {
        sets.push(format!("run.duration_s={d}"));
    }
    sets
}

pub fn cmd_batch_scenarios(a: &BatchArgs, dir: &std::path::Path) -> Result<(), CliError> {
    use polyknee_supervisor::scenarios;
    use std::io::{IsTerminal, Write};
    let sets = scenario_sets(&a.run);
    let list =
        polyknee_common::profile::Scenario::load_dir_on(dir, a.run.profile.as_deref(), &sets)
            .map_err(CliError::tool)?;
    if a.rigs > polyknee_supervisor::rigs::MAX_RIGS {
        return Err(CliError::Usage(format!(
            "--rigs {}: at most {} rigs per scenario; pick fewer, e.g. --rigs 50",
            a.rigs,
            polyknee_supervisor::rigs::MAX_RIGS
        )));
    }
    let mut jobs = scenarios::jobs(&list, &a.controllers, &sets)?;
    let nominal = jobs.len();
    jobs.extend(scenarios::rig_jobs(
        &list,
        &a.controllers,
        &sets,
        a.rigs,
        a.rig_seed,
    )?);
    if let Some(j) = jobs.iter().find(|j| j.profile.run.forever()) {
        return Err(CliError::Usage(format!(
            "scenario `{}` runs forever: give it a run.duration_s, or --duration SECONDS",
            j.scenario.path.display()
        )));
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
    let out = scenarios::run_jobs(&jobs, threads, &progress).map_err(CliError::tool)?;
    let wall = t0.elapsed().as_secs_f64();
    if bar {
        eprintln!();
    }
    let all: Vec<_> = out.iter().map(|(r, _)| r.clone()).collect();
    let (results, rig_results) = all.split_at(nominal.min(all.len()));
    let results = results.to_vec();
    print!("{}", scenarios::table(&results));
    if a.rigs > 0 {
        let figures = scenarios::rig_figures(rig_results);
        print!("{}", scenarios::rig_table(&figures, a.rig_seed));
    }
    let sum: f64 = out.iter().map(|(_, w)| w).sum();
    println!(
        "{} runs on {threads} threads in {wall:.2} s wall (the runs one by one: {sum:.2} s)",
        out.len()
    );
    if let Some(p) = &a.json {
        let json = serde_json::to_string_pretty(&results).map_err(CliError::tool)?;
        std::fs::write(p, json + "\n").map_err(CliError::write(p))?;
        println!("results written to {}", p.display());
    }
    if let Some(p) = &a.run.csv {
        std::fs::write(p, scenarios::csv(&results)).map_err(CliError::write(p))?;
        println!("results written to {}", p.display());
    }
    if let Some(p) = &a.plot {
        let bars: Vec<_> = results
            .iter()
            .map(|r| polyknee_plot::bars::ErrorBar {
                scenario: r.scenario.clone(),
                controller: r.controller.clone(),
                max_error_deg: r.max_error_deg,
                rms_error_deg: r.rms_error_deg,
            })
            .collect();
        polyknee_plot::bars::plot(&bars, p).map_err(CliError::tool)?;
        println!("plot written to {}", p.display());
    }
    Ok(())
}

pub fn cmd_batch(a: &BatchArgs) -> Result<(), CliError> {
    if let Some(dir) = &a.scenarios {
        return cmd_batch_scenarios(a, dir);
    }
    if a.json.is_some() || a.plot.is_some() {
        return Err(
            "--json and --plot go with --scenarios DIR (one profile: --summary, `polyknee plot`)"
                .into(),
        );
    }
    if a.rigs > 0 {
        return Err(
            "--rigs goes with --scenarios DIR (random rigs are drawn around each scenario)".into(),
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
    let rows = polyknee_supervisor::batch::run_batch(&profile).map_err(CliError::tool)?;
    let facts = RunFacts {
        mode: "batch".into(),
        wall_s: t0.elapsed().as_secs_f64(),
        ..RunFacts::default()
    };
    let summary = Summary::new(&profile, &rows, facts);
    outputs(args, &summary)?;
    let csv = match &args.csv {
        Some(p) => {
            write_csv(p, &rows).map_err(CliError::write(p))?;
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
