//! `polyknee bench hop|chain|jitter|startup`: what zero-copy shared memory and the real-time
//! options buy, measured on this machine in one run against the obvious alternative, a
//! Unix-domain socket (issue #6).
//!
//! - [`hop`]: one hop, ping-pong — our topic helpers vs iceoryx2 used directly vs a socket.
//! - [`chain`]: encoder → controller → motor at 1 kHz in three processes, over our topics and
//!   over sockets, per wait strategy, placement and scheduler; latency, CPU, clock jitter.
//! - [`jitter`]: the encoder clock over a long run: lateness, period jitter, misses.
//! - [`startup`]: `polyknee run` → first motor command, and each service's resident memory.
//!
//! The processes of a bench are `polyknee-bench-peer` ([`peer`]): each gets its role and
//! real-time options ([`polyknee_runtime::rt`]) as JSON, reports `ready`, starts at a common
//! CLOCK_MONOTONIC time, writes its raw samples and reports CPU time and wait counters. Every
//! group runs in its own iceoryx2 domain and temp directory, removed afterwards. Figures are
//! printed as tables, or with `--json` as JSON (latencies in µs); [`stats`] computes them.
//! `POLYKNEE_BENCH_KEEP=1` keeps each group's directory (raw sample files, the peers' logs) in
//! `$TMPDIR/polyknee-bench-*`. `polyknee-bench-peer bench …` runs the same subcommands as
//! `polyknee bench …`. Tests (`tests/perf.rs`) never assert on timing.

pub mod chain;
mod chain_measure;
mod chain_roles;
mod group;
pub mod hop;
mod hop_roles;
pub mod jitter;
pub mod peer;
mod raw;
mod roles;
pub mod startup;
pub mod stats;
mod wire;

use std::path::PathBuf;

pub use chain::{ChainArgs, ChainReport, run_chain};
pub use hop::{HopArgs, HopReport, run_hop};
pub use jitter::{JitterArgs, JitterReport, run_jitter};
pub use startup::{StartupArgs, StartupReport, run_startup};

/// The benches of issue #6, as `polyknee bench` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum PerfCmd {
    /// One hop, ping-pong: our topic helpers vs raw iceoryx2 vs a Unix socket, same payload
    /// and placement, in one run.
    Hop(HopArgs),
    /// The encoder → controller → motor chain at 1 kHz over our topics and over Unix sockets
    /// (blocking reads), in one run: latency, CPU, encoder jitter.
    Chain(ChainArgs),
    /// The encoder clock over a long run with the chain behind it: lateness, jitter, misses.
    Jitter(JitterArgs),
    /// `polyknee run` → first motor command, and each service's resident memory.
    Startup(StartupArgs),
}

/// Why a hop, chain, jitter or start-up bench stopped.
#[derive(Debug, thiserror::Error)]
pub enum PerfError {
    /// The arguments leave nothing to measure, or ask for what cannot run (the message names
    /// the fix).
    #[error("{0}")]
    Args(String),
    /// An executable the bench starts is not built (the message names the build command).
    #[error("{0}")]
    NotBuilt(String),
    /// A file, directory or socket path.
    #[error("{}: {source}", path.display())]
    File {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file holds not what the bench expects (`/proc/<pid>/…`, a sample file).
    #[error("{}: {what}", path.display())]
    Contents {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A pipe, socket or process call failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// iceoryx2 (our helpers or iceoryx2 used directly) refused (its message).
    #[error("{0}")]
    Ipc(String),
    /// The measured exchange broke: no answer in time, an unexpected line on the handshake.
    #[error("{0}")]
    Protocol(String),
    /// A peer reported an error or broke the protocol.
    #[error("bench peer {role:?}: {what}")]
    Peer {
        /// Its role.
        role: peer::Role,
        /// What it said, or what was wrong with it.
        what: String,
    },
    /// A peer gave no answer in time.
    #[error("bench peer {role:?} gave no answer ({status}); its log {}: {tail}", log.display())]
    Silent {
        /// Its role.
        role: peer::Role,
        /// Its exit status, or "still running".
        status: String,
        /// Its log file.
        log: PathBuf,
        /// The last lines of the log, newest first.
        tail: String,
    },
    /// One configuration of a bench failed.
    #[error("{label}: {source}")]
    Variant {
        /// The configuration (transport, wait, placement).
        label: String,
        /// Why.
        source: Box<PerfError>,
    },
    /// JSON in or out.
    #[error("{what}: {source}")]
    Json {
        /// What was (de)serialised.
        what: String,
        /// serde_json's error.
        source: serde_json::Error,
    },
}

impl PerfError {
    /// `self` as the failure of configuration `label`.
    pub fn in_variant(self, label: impl Into<String>) -> Self {
        PerfError::Variant {
            label: label.into(),
            source: Box::new(self),
        }
    }
}

/// A [`PerfError::Json`] of `what`.
pub(crate) fn json_err(what: &str) -> impl FnOnce(serde_json::Error) -> PerfError + '_ {
    move |source| PerfError::Json {
        what: what.to_string(),
        source,
    }
}

/// A [`PerfError::File`] of `path`.
pub(crate) fn file_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> PerfError + '_ {
    move |source| PerfError::File {
        path: path.to_path_buf(),
        source,
    }
}

fn print_json<T: serde::Serialize>(v: &T) -> Result<(), PerfError> {
    let s = serde_json::to_string_pretty(v).map_err(json_err("bench: json"))?;
    println!("{s}");
    Ok(())
}

/// Runs `cmd` and prints its figures (a table, or JSON with `--json`).
pub fn run(cmd: &PerfCmd) -> Result<(), PerfError> {
    match cmd {
        PerfCmd::Hop(a) => {
            let r = run_hop(a)?;
            if a.json {
                print_json(&r)
            } else {
                print!("{}", hop::hop_table(&r));
                Ok(())
            }
        }
        PerfCmd::Chain(a) => {
            let r = run_chain(a)?;
            if a.json {
                print_json(&r)
            } else {
                print!("{}", chain::chain_text(&r));
                Ok(())
            }
        }
        PerfCmd::Jitter(a) => {
            let r = run_jitter(a)?;
            if a.json {
                print_json(&r)
            } else {
                print!("{}", jitter::jitter_text(&r));
                Ok(())
            }
        }
        PerfCmd::Startup(a) => {
            let r = run_startup(a)?;
            if a.json {
                print_json(&r)
            } else {
                print!("{}", startup::startup_text(&r));
                Ok(())
            }
        }
    }
}
