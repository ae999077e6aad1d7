//! # Sensing beyond the AMT203-V: the drive's motor encoder and torque, fused with the knee
//!
//! The EPOS4 reads the Maxon motor's own encoder and its current; TPDO2 carries position
//! actual 0x6064 (increments) and torque actual 0x6077 (‰ of the rated torque 0x6076). The
//! pump is a positive-displacement machine, so motor turns predict rod travel between two
//! AMT203-V counts; [`fusion`] is the filter that joins the two (docs/MODELS.md "Fused
//! feedback").
//!
//! - [`config`]: `[sensing]`, the motor encoder's scale, the rated torque and the simulated
//!   sensors' options;
//! - [`fusion`]: the fused rod estimator (`controller.feedback = "fused"`).

pub mod config;
pub mod fusion;

pub use config::SensingConfig;
