//! # polyknee-runtime
//!
//! What a polyknee service process needs beyond its pure core: the only module that touches
//! iceoryx2 ([`ipc`]: nodes, domains, ports, waiting), the real-time options applied to the
//! process and the wait of its loop ([`rt`]), what every service shell shares ([`service`]:
//! arguments, start protocol, heartbeat), [`signals`] and the CLOCK_MONOTONIC [`clock`].
//!
//! The messages, topics, profile and timing contract it moves are `polyknee-common`'s (pure).
#![warn(missing_docs)]

pub mod clock;
pub mod ipc;
pub mod operator;
pub mod process;
pub mod rt;
pub mod runner;
pub mod service;
pub mod signals;
