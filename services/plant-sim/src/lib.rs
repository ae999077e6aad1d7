//! # polyknee-plant-sim
//!
//! The simulated world at the hardware interfaces: the EHA (pump, two-chamber single-rod
//! cylinder, leakage, make-up and relief valves, end stops) and the leg, driven by the motor
//! speed on `polyknee/motor/state`, publishing the true state on `polyknee/plant/state` (which
//! the simulated encoder samples). In lockstep it is the head of the chain: it publishes tick k,
//! waits for the motor state of tick k, integrates one control period and publishes tick k+1.
//!
//! - [`core::PlantSimCore`]: the physics for one period over plain values; no I/O.
//! - [`shell::run`]: ports, clock (real time) or tick chain (lockstep), flow control.
#![warn(missing_docs)]

pub mod amt203_server;
pub mod core;
pub mod node;
pub mod shell;
pub use polyknee_drive::sim_drive;
