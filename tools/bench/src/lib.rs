//! # polyknee-bench
//!
//! `polyknee bench`: benchmarks that print their figures (never timing assertions in tests).
//!
//! - [`faults`]: each fault (kill -9 of a service, SIGSTOP of the controller) repeated in real
//!   time on the graph the caller runs (`polyknee` passes its supervisor): fault → hold,
//!   restart and recovery.
//! - [`chaos`]: seeded random faults at random moments, several per run, each judged against
//!   the safety chain's promises (hold bound, restart, recovery, soft limits, no leaks).
//! - [`loopback`]: the EPOS4 driver against the simulated EPOS4 over cannelloni.
//! - [`perf`]: hop, chain, jitter and start-up benches (issue #6), with their helper process
//!   `polyknee-bench-peer`.
//!
//! Every percentile is [`polyknee_common::stats::percentile`] (nearest rank), so the p50/p99 of
//! one bench compare with another's. [`BenchCmd`] is the `polyknee bench` subcommand and
//! [`run`] prints its figures.
#![warn(missing_docs)]

mod args;
pub mod chaos;
pub mod faults;
mod frame;
pub mod loopback;
pub mod perf;

pub use args::{GraphBenchArgs, ProfileArgs};
pub use faults::{Fault, FaultFigures};
pub use frame::GraphRunner;
pub use loopback::{Latency, can_loopback};

/// Why a bench stopped.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A socket, file or system call failed.
    #[error("bench: {what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The simulated drive or the EPOS4 driver did not start (their message).
    #[error("{0}")]
    Drive(String),
    /// A run of the graph failed.
    #[error("{what}: {source}")]
    Run {
        /// Which run (fault and run number).
        what: String,
        /// The runner's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The profile (`--profile`, `--set`) did not load.
    #[error(transparent)]
    Profile(#[from] polyknee_common::profile::ProfileError),
    /// Figures did not serialise as JSON.
    #[error("bench: json: {0}")]
    Json(#[from] serde_json::Error),
    /// A hop, chain, jitter or start-up bench failed.
    #[error(transparent)]
    Perf(#[from] perf::PerfError),
}

/// `polyknee bench` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum BenchCmd {
    /// Repeat each fault (kill -9 of encoder, planner, controller, motor, plant-sim; SIGSTOP of
    /// the controller) in real time and report fault → hold, restart and recovery times.
    #[command(mut_arg("runs", |a| a.help("Runs per fault")))]
    Faults {
        /// `--runs` (per fault), `--json`, `--profile`, `--set`.
        #[command(flatten)]
        args: GraphBenchArgs,
    },
    /// Real-time runs in which seeded random faults (kill -9, SIGSTOP, encoder spike, NaN
    /// commands, frozen encoder) hit random services at random moments; every fault is checked
    /// against the safety chain's promises and a table per fault kind is printed.
    #[command(mut_arg("runs", |a| a.help("Runs (12.5 s each)")))]
    Chaos {
        /// `--runs` (of [`chaos::RUN_S`] each), `--json`, `--profile`, `--set`.
        #[command(flatten)]
        args: GraphBenchArgs,
        /// Seed of the fault plan (the same seed, the same faults at the same times).
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Latency, jitter, memory and start-up benches of issue #6 (hop, chain, jitter, startup).
    #[command(flatten)]
    Perf(perf::PerfCmd),
    /// EPOS4 driver ↔ simulated EPOS4 over cannelloni on 127.0.0.1: RPDO sent → TPDO received.
    CanLoopback {
        /// Cycle rate, Hz.
        #[arg(long, default_value_t = 1000)]
        rate: u64,
        /// Duration, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print JSON (latencies in µs).
        #[arg(long)]
        json: bool,
    },
}

/// Runs `cmd` and prints its figures (a table, or JSON with `--json`); `run_graph` runs the
/// process graph for `faults`.
pub fn run(cmd: &BenchCmd, run_graph: GraphRunner) -> Result<(), BenchError> {
    match cmd {
        BenchCmd::Faults { args } => {
            let figs = faults::faults(&args.profile.load()?, args.runs, run_graph)?;
            if args.json {
                println!("{}", serde_json::to_string(&figs)?);
            } else {
                print!("{}", faults::faults_table(&figs));
            }
            Ok(())
        }
        BenchCmd::Chaos { args, seed } => {
            let r = chaos::chaos(&args.profile.load()?, args.runs, *seed, run_graph)?;
            if args.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print!("{}", chaos::table(&r));
            }
            Ok(())
        }
        BenchCmd::Perf(c) => Ok(perf::run(c)?),
        BenchCmd::CanLoopback {
            rate,
            seconds,
            json,
        } => {
            let l = can_loopback(*rate, *seconds)?;
            if *json {
                println!("{}", serde_json::to_string(&l)?);
            } else {
                println!(
                    "cannelloni loopback at {rate} Hz over {seconds} s ({} cycles): RPDO sent -> TPDO received p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
                    l.samples, l.p50_us, l.p99_us, l.p999_us, l.max_us
                );
            }
            Ok(())
        }
    }
}
