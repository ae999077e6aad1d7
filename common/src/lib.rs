//! # polyknee-common
//!
//! The shared library of polyknee, a control stack for the polycentric knee exoskeleton with an
//! electro-hydraulic actuator (EHA) of the paper in `shared/paper/polycentric-knee-eha.md`.
//!
//! What is here:
//! - the paper's models, free of I/O: [`kinematics`] (four-bar linkage, eq. 1–7, rod-length
//!   polynomials, eq. 10/11), [`hydraulics`] (pump, single-rod cylinder, valves, motor, eq. 12–17),
//!   [`control`] (SMC of eq. 27, observer, PID, open loop), [`trajectory`] (reference generators);
//! - [`profile`]: TOML profiles → typed, validated configuration with `--set` overrides;
//! - [`msg`] and [`topics`]: the fixed-size messages and one contract per topic;
//! - [`ipc`]: the only module that touches iceoryx2 (nodes, domains, ports, waiting);
//! - [`service`]: what every service shell shares (arguments, start protocol, heartbeat).
//!
//! Where to start: [`profile::Profile`], then [`topics`] and [`ipc`]. The batch runner (all
//! cores in one loop) is `polyknee_supervisor::batch`.
#![warn(missing_docs)]

pub mod amt203;
pub mod canopen;
pub mod clock;
pub mod control;
pub mod hydraulics;
pub mod ipc;
pub mod kinematics;
pub mod msg;
pub mod profile;
pub mod rt;
pub mod service;
pub mod signals;
pub mod timing;
pub mod topics;
pub mod trajectory;
pub mod validate;
