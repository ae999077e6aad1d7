//! # polyknee-bridge-core
//!
//! The bridge's decisions, free of I/O and of the network stacks (no zenoh, tokio or iceoryx2),
//! so that tests and fuzz targets reach them without the bridge process:
//! - [`inbound`]: what an inbound Zenoh sample does (only ever a stop), the key names, the
//!   forwarding pace and the bounded queue;
//! - [`reference_gate`]: the remote planner's references, checked before they reach the graph.
#![warn(missing_docs)]

pub mod inbound;
pub mod reference_gate;
