//! # polyknee-planner
//!
//! Generates the knee reference (the paper's 0.1 Hz sine, a normal gait cycle, a chirp, a
//! smoothed step) and publishes `polyknee/reference` with the rod-length reference and its
//! 1st–3rd derivatives, which the SMC needs. It wakes on each encoder sample and publishes the
//! reference for that sample's tick, so the controller always pairs a measurement with the
//! reference of the same instant.
//!
//! - [`core::PlannerCore`]: tick → [`ReferenceSample`](polyknee_common::msg::ReferenceSample); no I/O.
//! - [`shell::run`]: ports and heartbeat.
#![warn(missing_docs)]

pub mod core;
pub mod node;
pub mod shell;
