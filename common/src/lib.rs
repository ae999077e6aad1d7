//! # polyknee-common
//!
//! The shared library of polyknee, a control stack for the polycentric knee exoskeleton with an
//! electro-hydraulic actuator (EHA) of the paper *Design and Control of a Polycentric Knee
//! Exoskeleton Using an Electro-Hydraulic Actuator*.
//!
//! What is here:
//! - the paper's models, free of I/O: [`kinematics`] (four-bar linkage, eq. 1–7, rod-length
//!   polynomials, eq. 10/11), [`hydraulics`] (pump, single-rod cylinder, valves, motor, eq. 12–17),
//!   [`control`] (SMC of eq. 27, observer, PID, open loop), [`trajectory`] (reference generators);
//! - [`profile`]: TOML profiles → typed, validated configuration with `--set` overrides;
//! - [`msg`] and [`topics`]: the fixed-size messages and one contract per topic;
//! - [`rt`]: the real-time options of a service (applied by `polyknee-runtime`);
//! - [`timing`], [`inject`], [`stats`]: the timing contract, fault injection, statistics.
//!
//! This crate is pure: no iceoryx2, clap or libc. The feature `zero-copy` derives iceoryx2's
//! `ZeroCopySend` on the messages (enabled by `polyknee-runtime`, which holds ipc, the real-time
//! calls, the service protocol, signals and the clock).
//!
//! Where to start: [`profile::Profile`], then [`topics`]. The batch runner (all
//! cores in one loop) is `polyknee_supervisor::batch`.
#![warn(missing_docs)]

pub mod inject;
pub mod msg;
pub mod node;
pub mod profile;
pub mod rt;
pub mod stats;
pub mod timing;
pub mod topics;

// The protocol cores and the models live in their own crates (no iceoryx2, clap or libc);
// their old paths under `polyknee_common` stay valid.
/// The AMT203-V protocol core: crate `polyknee-amt203`.
pub use polyknee_amt203 as amt203;
/// The CANopen CiA 301/402 core: crate `polyknee-canopen`.
pub use polyknee_canopen as canopen;
/// Control laws (SMC, PID, observer): crate `polyknee-models`.
pub use polyknee_models::control;
pub use polyknee_models::disturbance;
/// The EHA's hydraulics: crate `polyknee-models`.
pub use polyknee_models::hydraulics;
/// The four-bar linkage: crate `polyknee-models`.
pub use polyknee_models::kinematics;
/// The drive's measurements and the fused estimator: crate `polyknee-models`.
pub use polyknee_models::sensing;
/// Reference generators: crate `polyknee-models`.
pub use polyknee_models::trajectory;
/// Profile validation helpers: crate `polyknee-validate`.
pub use polyknee_validate as validate;
