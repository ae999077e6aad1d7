//! # polyknee-models
//!
//! The paper's physics and control, free of I/O (no IPC, no clock, no device): the models of
//! *Design and Control of a Polycentric Knee Exoskeleton Using an Electro-Hydraulic Actuator*.
//!
//! - [`kinematics`]: the four-bar linkage (eq. 1–7) and the rod-length polynomials (eq. 10/11,
//!   Table 1);
//! - [`hydraulics`]: pump, single-rod cylinder, valves and motor (eq. 12–17, Table 2);
//! - [`control`]: the SMC of eq. 27, its observer, the PID baseline, open loop;
//! - [`trajectory`]: reference generators (sine, gait cycle, chirp, step) with derivatives;
//! - [`disturbance`]: the real device's loads and imperfections (gravity, seal friction,
//!   entrained air, the wearer, drive, encoder, wear), all off by default;
//! - [`sensing`]: the drive's motor encoder and torque (`[sensing]`) and the fused rod
//!   estimator;
//! - [`reference`]: the one [`reference::Reference`] value they produce and the laws track.
//!
//! Every configuration section validates itself and reports a
//! [`polyknee_validate::ConfigError`] naming the key.
#![warn(missing_docs)]

pub mod control;
pub mod disturbance;
pub mod hydraulics;
pub mod kinematics;
pub mod reference;
pub mod sensing;
pub mod trajectory;

/// Profile validation helpers, re-exported for the models' `validate` methods.
pub use polyknee_validate as validate;
