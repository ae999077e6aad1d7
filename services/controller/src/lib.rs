//! # polyknee-controller
//!
//! The sliding-mode controller of eq. 27 (and the PID and open-loop baselines) at the control
//! rate. It wakes on each encoder sample, pairs it with the reference of the same tick, and
//! publishes the motor speed command on `polyknee/motor/command` (it is the only process allowed
//! to) and its internals on `polyknee/controller/status`. A stale or invalid encoder gives a hold
//! command, never a guess.
//!
//! - [`core::ControllerCore`]: one control period over plain values; no I/O.
//! - [`fused::FusedFeedback`]: `controller.feedback = "fused"`, the AMT203-V fused with the
//!   motor's encoder, and the frozen-encoder check on the travel it measured; no I/O.
//! - [`pairing::Pairing`]: encoder sample and reference paired by tick, their deadlines and the
//!   stale hold, time passed in; no I/O.
//! - [`shell::run`]: ports, clock, heartbeat.
#![warn(missing_docs)]

pub mod core;
pub mod fused;
pub mod node;
pub mod pairing;
pub mod shell;
