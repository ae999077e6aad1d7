//! [`SimSpi`]: an in-process `SpiDevice` over the simulated AMT203.

use std::fmt;

use embedded_hal::spi::{self, ErrorType, Operation, SpiDevice};
use polyknee_common::amt203::Amt203Device;

/// A `SpiDevice` whose peer is an [`Amt203Device`] in the same process. One transaction is one
/// chip-select cycle and must carry exactly one byte (as the AMT203 requires); longer ones are
/// rejected with [`SimSpiError::MultiByte`] before any byte reaches the device.
#[derive(Debug, Clone, Default)]
pub struct SimSpi {
    device: Amt203Device,
}

/// Why [`SimSpi`] refused a transaction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimSpiError {
    /// The transaction held chip select low for more than one byte.
    MultiByte {
        /// Bytes in the transaction.
        bytes: usize,
    },
}

impl fmt::Display for SimSpiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::MultiByte { bytes } => write!(
                f,
                "simulated AMT203: one transaction carried {bytes} bytes; the AMT203 needs chip \
                 select released after every byte (one transaction per byte)"
            ),
        }
    }
}

impl std::error::Error for SimSpiError {}

impl spi::Error for SimSpiError {
    fn kind(&self) -> spi::ErrorKind {
        spi::ErrorKind::Other
    }
}

impl SimSpi {
    /// A link to `device`.
    pub fn new(device: Amt203Device) -> Self {
        Self { device }
    }

    /// The simulated encoder.
    pub fn device(&self) -> &Amt203Device {
        &self.device
    }

    /// The simulated encoder, mutably (set the angle, inject faults, power-cycle).
    pub fn device_mut(&mut self) -> &mut Amt203Device {
        &mut self.device
    }

    /// Gives the simulated encoder back.
    pub fn into_device(self) -> Amt203Device {
        self.device
    }
}

impl ErrorType for SimSpi {
    type Error = SimSpiError;
}

impl SpiDevice for SimSpi {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Self::Error> {
        polyknee_transport::spi_one_byte::transaction(
            operations,
            |bytes| SimSpiError::MultiByte { bytes },
            |b| Ok(self.device.exchange(b)),
        )
    }
}

/// A [`SimSpi`] whose device is shared with the code that moves it (one thread: `polyknee batch`
/// on a profile with the simulated AMT203-V, where plant-sim's node sets the angle).
#[derive(Debug, Clone)]
pub struct SharedSimSpi {
    device: std::rc::Rc<std::cell::RefCell<Amt203Device>>,
}

impl SharedSimSpi {
    /// A link to `device`.
    pub fn new(device: std::rc::Rc<std::cell::RefCell<Amt203Device>>) -> Self {
        Self { device }
    }
}

impl ErrorType for SharedSimSpi {
    type Error = SimSpiError;
}

impl SpiDevice for SharedSimSpi {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Self::Error> {
        let device = &self.device;
        polyknee_transport::spi_one_byte::transaction(
            operations,
            |bytes| SimSpiError::MultiByte { bytes },
            |b| Ok(device.borrow_mut().exchange(b)),
        )
    }
}
