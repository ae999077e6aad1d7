//! # polyknee-recorder
//!
//! Records every topic of a run into an MCAP file that Foxglove and PlotJuggler open, and reads
//! such files back, complete or cut anywhere.
//!
//! - [`schema`]: one channel per topic (JSON messages, JSON Schema from schemars), the timing
//!   channels `/timing/<service>/<topic>` and `/timing/recorder/<topic>`, and `/events` as
//!   `foxglove.Log`.
//! - [`writer::McapRecorder`]: typed samples in, zstd chunks out, each flushed when it closes, so
//!   a killed recorder loses at most the open chunk. No I/O besides the file, no clock.
//! - [`reader::read_recording`]: every message of every complete chunk, `truncated` when the
//!   footer is missing; an error naming the file when it is not MCAP.
//! - [`shell`]: the `polyknee-recorder` process (subscribe to everything, wait on all topics,
//!   write, acknowledge motor-state ticks in its heartbeat for lockstep flow control).
//!
//! Where to start: [`reader::read_recording`] to use a recording, [`shell::run`] for the
//! process. Log times are the samples' `header.stamp_ns` (CLOCK_MONOTONIC ns); the `polyknee`
//! metadata record has the offset to unix time.
#![warn(missing_docs)]

mod error;
pub mod reader;
pub mod schema;
pub mod shell;
pub mod writer;

pub use error::RecorderError;
pub use reader::{ChannelInfo, Message, Recording, read_recording};
pub use writer::{McapRecorder, ProfileInfo};

#[cfg(test)]
mod tests;
