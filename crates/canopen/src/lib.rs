//! # CANopen CiA 301/402 subset for the Maxon EPOS4 (issue #3)
//!
//! Sans-IO: no sockets, no clock, no threads; time is a `u64` in ns passed in by the caller.
//! One set of frame codecs serves both sides of the bus:
//! - [`host::DriveHost`], the motor service's core: the start-up script by SDO, NMT, host
//!   heartbeat, the CiA 402 enable sequence, RPDO1 + SYNC per control cycle, TPDO/EMCY decoding,
//!   fault reset, shutdown;
//! - [`device::DriveDevice`], the simulated EPOS4 in plant-sim, with the real factory defaults.
//!
//! Both follow quinn-proto's contract: `handle_frame` / `handle_timeout` in, `poll_transmit`,
//! `poll_timeout`, `poll_event` out. Frames travel over a [`transport::CanTransport`]:
//! [`transport::MemoryBus`] (in-process, tests), `polyknee_transport::cannelloni::UdpCannelloni` (processes,
//! or a real bus through the `cannelloni` daemon) or SocketCAN (in the motor service).
//!
//! Codecs: [`frame`] (CanFrame, COB-IDs), [`nmt`] (NMT, heartbeat, SYNC), [`emcy`], [`sdo`],
//! [`pdo`], [`cia402`]. Every `parse` checks the identifier and length first and never panics;
//! every `emit` writes all bytes, padding zero.
//!
//! ## Bus load (docs/HARDWARE.md, bus schedule)
//! A standard frame with n data bytes is 47 + 8n bits plus at most ⌊(34 + 8n − 1)/4⌋ stuff bits
//! ([`frame_bits_worst_case`]). One control cycle is 4 frames: RPDO1 (6 B, 115 bit), SYNC
//! (0 B, 55 bit), TPDO1 (6 B, 115 bit), TPDO2 (8 B, 135 bit) = 420 bit; at 1 Mbit/s that is
//! 21.0 % at 500 Hz and 42.0 % at 1 kHz. The two heartbeats (1 B, 65 bit each, every 20 ms)
//! add 0.65 %: 21.65 % and 42.65 % in all (unit test `tests_busload`).
//!
//! Where to start: [`host::DriveHost`], then [`device::DriveDevice`], then `tests_pair.rs`.

pub mod cannelloni;
pub mod cia402;
pub mod conformance;
pub mod device;
mod device_motion;
mod device_od;
mod device_pdo;
mod device_sdo;
pub mod emcy;
pub mod frame;
pub mod host;
pub mod host_config;
mod host_events;
pub mod host_recovery;
mod host_rx;
mod host_script;
pub mod nmt;
pub mod pdo;
pub mod sdo;
pub mod transport;

#[cfg(test)]
mod tests_busload;
#[cfg(test)]
mod tests_cia402;
#[cfg(test)]
mod tests_device;
#[cfg(test)]
mod tests_golden;
#[cfg(test)]
mod tests_pair;
#[cfg(test)]
mod tests_pair_faults;
#[cfg(test)]
mod tests_prop;
#[cfg(test)]
mod tests_transport;

pub use cannelloni::CannelloniConfig;
pub use cia402::{Cia402State, Controlword, Statusword};
pub use device::{DeviceEvent, DriveDevice, DriveDeviceConfig};
pub use frame::{CanFrame, DecodeError, NodeId, PdoNum};
pub use host::{DriveEvent, DriveHost, DriveHostError, DriveStatus, FaultKind, HostPhase};
pub use host_config::DriveHostConfig;
pub use nmt::NmtState;
pub use transport::{CanError, CanTransport, FaultConfig, FaultyBus, MemoryBus, MemoryEndpoint};

/// Worst-case length on the wire of a standard (11-bit) data frame with `data_len` bytes, bits:
/// 47 + 8n (SOF … EOF plus the 3-bit interframe space) and ⌊(34 + 8n − 1)/4⌋ stuff bits over
/// the 34 + 8n stuffed bits (SOF to CRC).
pub const fn frame_bits_worst_case(data_len: u8) -> u32 {
    let n = data_len as u32;
    47 + 8 * n + (34 + 8 * n - 1) / 4
}
