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
//! real-time options ([`polyknee_common::rt`]) as JSON, reports `ready`, starts at a common
//! CLOCK_MONOTONIC time, writes its raw samples and reports CPU time and wait counters. Every
//! group runs in its own iceoryx2 domain and temp directory, removed afterwards. Figures are
//! printed as tables, or with `--json` as JSON (latencies in µs); [`stats`] computes them.
//! `POLYKNEE_BENCH_KEEP=1` keeps each group's directory (raw sample files, the peers' logs) in
//! `$TMPDIR/polyknee-bench-*`. Until `polyknee bench` is wired, `polyknee-bench-peer bench …`
//! runs the same subcommands. Tests never assert on timing.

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

#[cfg(test)]
mod tests;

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

fn print_json<T: serde::Serialize>(v: &T) -> Result<(), String> {
    let s = serde_json::to_string_pretty(v).map_err(|e| format!("bench: json: {e}"))?;
    println!("{s}");
    Ok(())
}

/// Runs `cmd` and prints its figures (a table, or JSON with `--json`).
pub fn run(cmd: &PerfCmd) -> Result<(), String> {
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
