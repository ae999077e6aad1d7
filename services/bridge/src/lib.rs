//! # polyknee-bridge
//!
//! The link from a run to other hosts, without a home-made protocol:
//! - a **Foxglove live view**: the Foxglove SDK's WebSocket server, with the same channel names,
//!   JSON Schemas and JSON messages as the MCAP recording (a layout made on a recording works
//!   live);
//! - **Zenoh** (peer mode, TCP/TLS): every forwarded topic at `polyknee/<domain>/<topic>`, and
//!   one inbound key, `polyknee/<domain>/operator/stop`, that disarms the graph (the motor
//!   holds). Every other inbound sample is dropped and counted.
//!
//! It is an ordinary service (READY, heartbeat, supervised and restarted), runs at the lowest
//! priority, subscribes only to what it forwards, decimates each topic to `bridge.rate_hz`, and
//! never publishes on a control topic. Its iceoryx2 side never waits for the network: samples go
//! through a bounded queue that drops its oldest entry (counted) when the network side is
//! behind; the graph does not depend on it (its death neither disarms nor stops the run).
//!
//! - [`core`]: the decisions, I/O-free (what an inbound sample does, keys, pace, queue).
//! - [`sample`]: the forwarded channels and their JSON, from polyknee-recorder's schemas.
//! - [`handshake`]: the protocol's old subprotocol name for older viewers.
//! - [`net`]: the network thread (tokio, Foxglove server, Zenoh session).
//! - [`shell`]: the `polyknee-bridge` process.
//! - [`remote`]: `polyknee-remote`, the other host's end (stop, watch, put, planner).
//! - [`planner`] and [`relay`]: `[services] planner = "zenoh"`, the planner slot
//!   (`polyknee-bridge --role planner`) that takes the reference from a planner on another
//!   host; [`planner::ReferenceGate`] decides, I/O-free, what of it reaches the controller.
//!
//! docs/TELEMETRY.md has the Foxglove recipe, the Zenoh keys and their encoding, and the TLS and
//! access-control setup for a lab network.
#![warn(missing_docs)]

/// The bridge's inbound decisions: crate `polyknee-bridge-core`.
pub use polyknee_bridge_core::inbound as core;
pub mod handshake;
pub mod net;
/// The remote reference gate: crate `polyknee-bridge-core`.
pub use polyknee_bridge_core::reference_gate as planner;
pub mod relay;
pub mod remote;
pub mod sample;
pub mod shell;
