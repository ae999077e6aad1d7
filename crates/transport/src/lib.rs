//! # polyknee-transport
//!
//! The byte and frame links of polyknee's device protocols, so that the protocol cores
//! (`polyknee-canopen`, `polyknee-amt203`) hold no sockets:
//! - [`cannelloni`]: CAN frames over UDP in the cannelloni v2 format (sim-wire, or a real bus
//!   through the `cannelloni` daemon);
//! - [`socketcan`]: the real CAN bus through the Linux kernel (feature `socketcan`, default);
//! - [`amt203_udp`]: the AMT203-V's SPI bytes over UDP to plant-sim's simulated encoder;
//! - [`spi_one_byte`]: the one-byte-per-transaction rule of the AMT203 links.
#![warn(missing_docs)]

pub mod amt203_udp;
pub mod cannelloni;
pub mod socketcan;
pub mod spi_one_byte;
