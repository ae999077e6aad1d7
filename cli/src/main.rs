//! `polyknee`: the command. A dispatcher: each command's work is in a module of its own (and the
//! supervisor, batch, replay and tools in their library crates).

mod args;
mod batch_cmd;
mod error;
mod identify_cmd;
mod long_cmd;
mod operator;
mod run_cmd;
mod tools_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use polyknee_common::profile::Profile;

use crate::args::{BatchArgs, RunArgs, SoakArgs, TuneArgs};
use crate::batch_cmd::cmd_batch;
use crate::error::CliError;
use crate::long_cmd::{cmd_soak, cmd_tune};
use crate::operator::{cmd_arm, cmd_clean, cmd_domains, cmd_stop};
use crate::run_cmd::cmd_run;
use crate::tools_cmd::{bench_graph, cmd_plot, lockstep_rows};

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

/// `polyknee bench`: the bench crate's benches, and identify's (which needs the supervisor).
#[derive(Subcommand)]
enum BenchWhich {
    #[command(flatten)]
    Tools(polyknee_bench::BenchCmd),
    /// Identify on seeded random "unknown rigs" recorded through the five processes: per
    /// parameter the median and worst relative error, the validation fit, identify's time, and
    /// the identified overlay's 30 s experiment against the hidden rig's.
    Identify(identify_cmd::BenchIdentifyArgs),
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
    /// Estimate the rig's plant (drive speed limit and response, leakage, seal friction,
    /// entrained air, leg mass, transport delay) from a recording; writes a profile overlay.
    Identify(identify_cmd::IdentifyArgs),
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
        which: BenchWhich,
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
    /// List the domains here and their live processes (where `polyknee run` graphs run).
    Domains,
    /// Remove the shared memory and files a crashed run left in a domain.
    Clean {
        /// Domain (iceoryx2 prefix); default: the default profile's, or POLYKNEE_DOMAIN.
        #[arg(long)]
        domain: Option<String>,
    },
}

fn main() -> ExitCode {
    polyknee_runtime::service::init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        None => cmd_run(&RunArgs::default()),
        Some(Cmd::Run(a)) => cmd_run(&a),
        Some(Cmd::Batch(a)) => cmd_batch(&a),
        Some(Cmd::Tune(a)) => cmd_tune(&a),
        Some(Cmd::Identify(a)) => identify_cmd::cmd_identify(&a),
        Some(Cmd::Soak(a)) => cmd_soak(&a),
        Some(Cmd::Clean { domain }) => cmd_clean(domain),
        Some(Cmd::Domains) => cmd_domains(),
        // its own exit status: 1 when outputs differ, 2 on bad input
        Some(Cmd::Replay(a)) => return polyknee_supervisor::regress::replay_main(&a),
        Some(Cmd::Units(a)) => polyknee_supervisor::units::units_main(&a).map_err(CliError::tool),
        Some(Cmd::Top(a)) => polyknee_top::run_top(&a).map_err(CliError::tool),
        Some(Cmd::Plot(a)) => cmd_plot(&a),
        Some(Cmd::Sweep(a)) => {
            let batch = |p: &Profile| {
                polyknee_supervisor::batch::run_batch(p).map_err(polyknee_sweep::RunnerError::from)
            };
            let lockstep =
                |p: &Profile| lockstep_rows(p).map_err(polyknee_sweep::RunnerError::from);
            polyknee_sweep::sweep_main(&a, &batch, Some(&lockstep))
                .map(|_| ())
                .map_err(CliError::tool)
        }
        Some(Cmd::Arm { domain }) => cmd_arm(domain, true),
        Some(Cmd::Disarm { domain }) => cmd_arm(domain, false),
        Some(Cmd::Stop { domain }) => cmd_stop(domain),
        Some(Cmd::Bench {
            which: BenchWhich::Tools(which),
        }) => polyknee_bench::run(&which, &bench_graph).map_err(CliError::tool),
        Some(Cmd::Bench {
            which: BenchWhich::Identify(a),
        }) => identify_cmd::cmd_bench_identify(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("polyknee: {e}");
            // a refusal is an answer (1); anything else is bad input or no answer (2)
            ExitCode::from(if matches!(e, CliError::Refused(_)) {
                1
            } else {
                2
            })
        }
    }
}
