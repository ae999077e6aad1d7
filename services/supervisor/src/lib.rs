//! # polyknee (the supervisor)
//!
//! The `polyknee` command: `run` starts a profile's process graph (plant-sim, motor, encoder,
//! planner, controller) as separate processes on one iceoryx2 domain, starts them in order,
//! records every tick, stops them cleanly and reports; `batch` runs the same cores in one
//! process without IPC; `clean` removes a domain's stale shared memory.
//!
//! - [`record`]: per-tick rows and the summary (max/RMS error, misses) — shared by `run` and `batch`.
//! - [`batch::run_batch`]: the five cores closed in one loop, exactly the lockstep chain.
//! - [`graph`]: spawning, watching and stopping the service processes.
//! - [`run::run`]: the `polyknee run` orchestration.
//! - [`bench`]: benchmarks that print their figures.
#![warn(missing_docs)]

pub mod batch;
pub mod bench;
pub mod graph;
pub mod plot;
pub mod record;
pub mod run;
pub mod sweep;
pub mod top;
