//! # polyknee-recorder
//!
//! The `polyknee-recorder` process ([`shell`], its pass rules in [`pace`]): subscribes to every topic, waits on all of them,
//! writes them through `polyknee-recording`'s split MCAP writer and acknowledges motor-state
//! ticks in its heartbeat for lockstep flow control. The format, the writer and the reader are
//! `polyknee-recording`'s, re-exported here under their old paths.
#![warn(missing_docs)]

pub mod pace;
pub mod shell;

pub use polyknee_recording::*;
