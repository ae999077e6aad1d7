//! # polyknee (the supervisor)
//!
//! The `polyknee` command: `run` starts a profile's process graph (plant-sim, motor, encoder,
//! planner, controller) as separate processes on one iceoryx2 domain, starts them in order,
//! records every tick, stops them cleanly and reports; `batch` runs the same cores in one
//! process without IPC; `clean` removes a domain's stale shared memory.
//!
//! - [`record`]: per-tick rows and the summary (max/RMS error, misses) — crate
//!   `polyknee-runlog`, shared by `run`, `batch` and the tools.
//! - [`batch::run_batch`]: the five cores closed in one loop, exactly the lockstep chain.
//! - [`graph`]: spawning, watching and stopping the service processes.
//! - [`run::run`]: the `polyknee run` orchestration (the shell); [`supervise`]: its decisions,
//!   an I/O-free state machine.
//! - [`rundir`]: run directories (`runs/<timestamp>-<profile>-<mode>/`) with bounded disk use.
//! - [`replay`]: an MCAP recording back into rows.
//! - [`regress`]: `polyknee replay`, one service's core fed a recording's inputs, its outputs
//!   compared tick by tick with the recorded ones.
//! - [`tune`]: `polyknee tune`, gains searched by CMA-ES over a scenario library;
//!   [`rigs`]: the random rigs drawn around a scenario (domain randomisation).
//! - [`notify`]: systemd readiness, watchdog and stop notifications of `polyknee run`;
//!   [`units`]: `polyknee units`, the systemd units of a profile.
//!
//! The tools the `polyknee` binary also exposes live in crates of their own under `tools/`, so
//! this library links no terminal UI and no plotting: `polyknee bench` (crate `polyknee-bench`),
//! `polyknee top` (`polyknee-top`), `polyknee plot` (`polyknee-plot`), `polyknee sweep`
//! (`polyknee-sweep`).
#![warn(missing_docs)]

pub mod batch;
pub mod graph;
pub mod identify;
pub mod notify;
pub use polyknee_runlog as record;
pub mod regress;
pub use polyknee_recording::rows as replay;
pub mod rigs;
pub mod run;
pub mod rundir;
pub mod scenarios;
pub mod soak;
pub mod supervise;
pub mod tune;
pub mod units;
