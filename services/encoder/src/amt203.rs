//! The AMT203-V driver over `embedded_hal::spi::SpiDevice`, and its links.
//!
//! [`Amt203`] runs the sans-IO sequences of [`polyknee_common::amt203`] ([`PositionRead`],
//! [`SetZero`]) over any `SpiDevice`: one `transaction` per byte (chip select released between
//! bytes, as the AMT203 requires), then the inter-byte gap from a `DelayNs`. Links:
//! - [`SimSpi`]: in-process over an [`Amt203Device`]; rejects transactions of more than one
//!   byte, so a driver that forgets the per-byte chip-select release fails its tests;
//! - [`VirtualSpi`]: UDP to the simulated AMT203 in plant-sim, one datagram per byte
//!   ([`polyknee_common::amt203::link`]);
//! - `spidev` (feature `spidev`): [`open_spidev`], the real encoder via linux-embedded-hal.
//!
//! Protocol errors are retried `retries` times (a fresh drain each time); bus errors are not.

use std::fmt;

use embedded_hal::delay::DelayNs;
use embedded_hal::spi::SpiDevice;
pub use polyknee_common::amt203::{
    Amt203Config, Amt203Device, Counts, Next, PositionRead, ReadError, SetZero,
};

mod delay;

mod sim;
#[cfg(feature = "spidev")]
mod spidev;

pub use delay::{NoDelay, StdDelay};
pub use polyknee_transport::amt203_udp::{LinkStats, VirtualSpi, VirtualSpiError};
pub use sim::{SharedSimSpi, SimSpi, SimSpiError};
#[cfg(feature = "spidev")]
pub use spidev::{SpidevOpenError, open_spidev};

/// Shortest chip-select-high gap the driver uses, µs (CUI AMT20 datasheet).
pub const MIN_GAP_US: u32 = 20;

/// Why a read or set-zero failed.
#[derive(Debug, Clone, PartialEq)]
pub enum Amt203Error<E> {
    /// The SPI link failed (ioctl error, UDP timeout, ...); not retried.
    Bus(E),
    /// The bytes came back but made no sense, after every retry (the last error).
    Protocol(ReadError),
}

impl<E: fmt::Display> fmt::Display for Amt203Error<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Bus(e) => write!(f, "AMT203 SPI bus error: {e}"),
            Self::Protocol(e) => write!(f, "{e}"),
        }
    }
}

impl<E: fmt::Display + fmt::Debug> std::error::Error for Amt203Error<E> {}

impl<E> From<ReadError> for Amt203Error<E> {
    fn from(e: ReadError) -> Self {
        Self::Protocol(e)
    }
}

/// Counters of the driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriverStats {
    /// Successful position reads.
    pub reads: u64,
    /// Sequences repeated after a protocol error.
    pub retries: u64,
    /// Calls that returned an error.
    pub failures: u64,
}

/// The AMT203-V on an SPI device.
#[derive(Debug)]
pub struct Amt203<SPI, D> {
    spi: SPI,
    delay: D,
    gap_us: u32,
    max_polls: u32,
    retries: u32,
    zero_poll_gap_us: u32,
    zero_max_polls: u32,
    stats: DriverStats,
}

impl<SPI: SpiDevice, D: DelayNs> Amt203<SPI, D> {
    /// A driver with the timing of `cfg` (validate it first; a `gap_us` below 20 µs is raised
    /// to 20, and poll counts of 0 to 1).
    pub fn new(spi: SPI, delay: D, cfg: &Amt203Config) -> Self {
        Self {
            spi,
            delay,
            gap_us: cfg.gap_us.max(MIN_GAP_US),
            max_polls: cfg.max_polls.max(1),
            retries: cfg.retries,
            zero_poll_gap_us: cfg.zero_poll_gap_us.max(MIN_GAP_US),
            zero_max_polls: cfg.zero_max_polls.max(1),
            stats: DriverStats::default(),
        }
    }

    /// Reads the position: drain, `rd_pos`, polls, echo, MSB, LSB; repeats the whole sequence
    /// up to `retries` times after a protocol error. At most
    /// `(retries + 1) · (17 + 1 + max_polls + 2)` bytes.
    pub fn read_position(&mut self) -> Result<Counts, Amt203Error<SPI::Error>> {
        let mut attempt = 0;
        loop {
            match self.read_once() {
                Ok(c) => {
                    self.stats.reads += 1;
                    return Ok(c);
                }
                Err(Amt203Error::Protocol(_)) if attempt < self.retries => {
                    attempt += 1;
                    self.stats.retries += 1;
                }
                Err(e) => {
                    self.stats.failures += 1;
                    return Err(e);
                }
            }
        }
    }

    fn read_once(&mut self) -> Result<Counts, Amt203Error<SPI::Error>> {
        let mut read = PositionRead::new(self.max_polls);
        let mut mosi = read.start();
        loop {
            let miso = self.exchange(mosi, self.gap_us)?;
            match read.on_miso(miso)? {
                Next::Send(byte) => mosi = byte,
                Next::Done(counts) => return Ok(counts),
            }
        }
    }

    /// Stores the current position as zero in the encoder's EEPROM (drain, `set_zero_point`,
    /// polls `zero_poll_gap_us` apart until 0x80). Not retried (each try is an EEPROM write).
    ///
    /// The new zero takes effect only after the encoder is **power-cycled** (datasheet); until
    /// then reads use the old zero. Zero only while the shaft is still, and not on every boot.
    pub fn set_zero(&mut self) -> Result<(), Amt203Error<SPI::Error>> {
        let mut zero = SetZero::new(self.zero_max_polls);
        let mut mosi = zero.start();
        let mut gap = self.gap_us;
        loop {
            let miso = match self.exchange(mosi, gap) {
                Ok(m) => m,
                Err(e) => {
                    self.stats.failures += 1;
                    return Err(e);
                }
            };
            match zero.on_miso(miso) {
                Ok(Next::Send(byte)) => mosi = byte,
                Ok(Next::Done(())) => return Ok(()),
                Err(e) => {
                    self.stats.failures += 1;
                    return Err(e.into());
                }
            }
            gap = if zero.is_polling() {
                self.zero_poll_gap_us
            } else {
                self.gap_us
            };
        }
    }

    /// One byte per chip-select cycle, then `gap_us` with chip select high.
    fn exchange(&mut self, mosi: u8, gap_us: u32) -> Result<u8, Amt203Error<SPI::Error>> {
        let mut buf = [mosi];
        self.spi
            .transfer_in_place(&mut buf)
            .map_err(Amt203Error::Bus)?;
        self.delay.delay_us(gap_us);
        Ok(buf[0])
    }

    /// Counters.
    pub fn stats(&self) -> DriverStats {
        self.stats
    }

    /// The SPI device (e.g. a [`SimSpi`], to set the simulated angle).
    pub fn spi(&self) -> &SPI {
        &self.spi
    }

    /// The SPI device, mutably.
    pub fn spi_mut(&mut self) -> &mut SPI {
        &mut self.spi
    }

    /// Hands the bus and the delay back (tests call `done()` on a mock).
    pub fn release(self) -> (SPI, D) {
        (self.spi, self.delay)
    }
}

#[cfg(test)]
mod tests;
