//! # polyknee-drive
//!
//! The drives of the motor service, as a library the service, `polyknee batch` and the
//! benchmarks share:
//!
//! - [`backend`]: [`backend::MotorBackend`], the trait a drive implements (apply a speed for a
//!   period, never blocking; the answer polled), and [`backend::SimMotor`], the model-level
//!   motor.
//! - [`epos4`]: the EPOS4 over CANopen ([`epos4::Epos4`]: `DriveHost` of `polyknee-canopen` on
//!   any [`epos4::CanLink`]).
//! - [`sensors`]: the simulated drive's position and torque readings of a plant state
//!   ([`sensors::SimSensors`]), shared by the model-level motor and the simulated EPOS4.
//! - [`sim_drive`]: the simulated EPOS4 (`DriveDevice`) served on the cannelloni link by a
//!   thread ([`sim_drive::SimDrive`]) or in the caller's thread on an in-process bus
//!   ([`sim_drive::LoopDrive`]).
#![warn(missing_docs)]

pub mod backend;
pub mod epos4;
pub mod sensors;
pub mod sim_drive;
