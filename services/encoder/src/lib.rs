//! # polyknee-encoder
//!
//! Reads the knee linkage's absolute encoder (AMT203-V, 12 bits) and publishes
//! `polyknee/encoder`: raw counts, linkage angle θ4, knee angle θp (eq. 1–7) and rod length
//! (eq. 10). In real time the encoder is the clock of the whole graph: it samples at the control
//! rate on an absolute CLOCK_MONOTONIC schedule. In lockstep it samples once per plant tick.
//!
//! - [`core::EncoderCore`]: counts → angles → rod length; no I/O.
//! - [`backend::EncoderBackend`]: where counts come from; [`backend::SimEncoder`] quantises the
//!   simulated plant's linkage angle (the AMT203 SPI backends plug in here).
//! - [`shell::run`]: ports, clock, heartbeat.
#![warn(missing_docs)]

pub mod amt203;
pub mod backend;
pub mod core;
pub mod node;
pub mod shell;
