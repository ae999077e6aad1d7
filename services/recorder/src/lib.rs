//! # polyknee-recorder
//!
//! Records every topic of a run into an MCAP file (work in progress).
#![warn(missing_docs)]
