//! # polyknee-motor
//!
//! Drives the Maxon motor of the EHA through its drive and owns the actuator's safety: it never
//! trusts its input. A stale command (older than `safety.command_deadline_periods`), NaN, an
//! unknown mode or a speed beyond `safety.max_command_rpm` becomes a hold (zero speed with the
//! drive enabled: the pump-controlled EHA then holds by hydraulic lock) and is counted.
//!
//! - [`guard::MotorGuard`]: command validation; no I/O.
//! - [`backend::MotorBackend`]: the drive; [`backend::SimMotor`] is the model-level motor
//!   (the EPOS4 over CANopen plugs in here).
//! - [`core::MotorCore`]: guard + backend for one period.
//! - [`watch::CommandWatch`]: the command watchdog (fresh → follow, stale → hold), time passed
//!   in; no I/O.
//! - [`can_fault::FaultyLink`]: the CAN link with the injected CAN faults
//!   (`motor:can-drop`, `motor:can-delay`).
//! - [`shell::run`]: ports, clock, heartbeat.
#![warn(missing_docs)]

pub use polyknee_drive::backend;
pub mod can_fault;
pub mod core;
pub use polyknee_drive::epos4;
pub mod guard;
pub mod node;
pub mod shell;
pub use polyknee_transport::socketcan;
pub mod watch;
