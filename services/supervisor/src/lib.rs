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
//! - [`rundir`]: run directories (`runs/<timestamp>-<profile>-<mode>/`) with bounded disk use.
//! - [`replay`]: an MCAP recording back into rows; [`plot`]: PNG figures; [`sweep`]: the
//!   frequency-response experiment; [`top`]: the live terminal view.
#![warn(missing_docs)]

pub mod batch;
pub mod bench;
pub mod graph;
pub mod perf;
pub mod plot;
pub mod record;
pub mod replay;
pub mod run;
pub mod rundir;
pub mod sweep;
pub mod top;
