//! # The CUI AMT203-V absolute encoder over SPI, free of I/O
//!
//! The protocol of the 12-bit encoder on the knee linkage (CUI AMT20 datasheet rev 1.14), shared
//! by the host driver in the encoder service and the simulated encoder in plant-sim, so that
//! both speak the same bytes. No I/O, no clock, no threads: callers move the bytes.
//!
//! - byte codec: [`NOP`], [`RD_POS`], [`SET_ZERO`], [`WAIT`], [`ZERO_DONE`], [`Command`], and
//!   the 12-bit position [`Counts`];
//! - host side: [`PositionRead`] and [`SetZero`], sans-IO state machines (`start()`, then
//!   `on_miso(byte)` → [`Next`]) with a FIFO drain first and bounded polls; [`ReadError`];
//! - device side: [`Amt203Device`], the simulated encoder answering byte by byte from a true
//!   angle, with [`Fault`] injection;
//! - [`link`]: the datagram codec of the virtual (UDP) link between the two processes;
//! - [`Plausibility`]: rejects and counts steps larger than the shaft can turn in one period;
//! - [`Amt203Config`] (host) and [`Amt203DeviceConfig`] (simulated device).
//!
//! Where to start: [`PositionRead`]; the driver over `embedded_hal::spi::SpiDevice` is
//! `polyknee_encoder::amt203::Amt203`.

mod codec;
mod config;
mod device;
pub mod link;
mod plausibility;
mod read;

pub use codec::{
    COUNTS_PER_TURN, Command, Counts, DEG_PER_COUNT, FIFO_LEN, MSB_POSITION_MASK, NOP, RD_POS,
    SET_ZERO, WAIT, ZERO_DONE,
};
pub use config::{Amt203Config, Amt203DeviceConfig};
pub use device::{Amt203Device, DeviceStats, Fault};
pub use plausibility::{Implausible, Plausibility, PlausibilityLimitError};
pub use read::{DRAIN_POLLS, Next, Phase, PositionRead, ReadError, Seen, SetZero};
