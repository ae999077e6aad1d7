//! The real AMT203-V on Linux spidev (feature `spidev`), through linux-embedded-hal.

use std::fmt;
use std::io;

use linux_embedded_hal::SpidevDevice;
use linux_embedded_hal::spidev::{SpiModeFlags, SpidevOptions};
use polyknee_common::amt203::Amt203Config;

/// Why the spidev device could not be opened or configured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SpidevOpenError {
    /// The device node does not exist (SPI not enabled, or no SPI at all, as in simulation).
    NoDevice {
        /// The path tried.
        path: String,
    },
    /// The device node exists but may not be opened by this user.
    Permission {
        /// The path tried.
        path: String,
    },
    /// Opening failed otherwise.
    Open {
        /// The path tried.
        path: String,
        /// The OS error.
        message: String,
    },
    /// The mode/speed/word size could not be set.
    Configure {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
}

impl fmt::Display for SpidevOpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoDevice { path } => write!(
                f,
                "no SPI device {path}: enable SPI on the onboard computer (dtparam=spi=on in \
                 /boot/firmware/config.txt, reboot, then check `ls /dev/spidev*`) or set \
                 `device_path`; in simulation use the virtual link to plant-sim's simulated AMT203"
            ),
            Self::Permission { path } => write!(
                f,
                "no permission to open SPI device {path}: add the service user to the `spi` \
                 group (`sudo usermod -aG spi $USER`, then log in again)"
            ),
            Self::Open { path, message } => {
                write!(f, "cannot open SPI device {path}: {message}")
            }
            Self::Configure { path, message } => write!(
                f,
                "cannot configure SPI device {path} (mode 0, 8-bit, `speed_hz`): {message}; \
                 check the controller supports the speed"
            ),
        }
    }
}

impl std::error::Error for SpidevOpenError {}

/// Opens `cfg.device_path` in SPI mode 0 (CPOL 0, CPHA 0), MSB first, 8-bit words, at
/// `cfg.speed_hz` (AMT203 max 1 MHz, 500 kHz default). Chip select is the kernel's: it is
/// released after each transaction, i.e. after each byte of [`super::Amt203`].
pub fn open_spidev(cfg: &Amt203Config) -> Result<SpidevDevice, SpidevOpenError> {
    let path = cfg.device_path.clone();
    let mut dev = SpidevDevice::open(&path).map_err(|e| match e.inner().kind() {
        io::ErrorKind::NotFound => SpidevOpenError::NoDevice { path: path.clone() },
        io::ErrorKind::PermissionDenied => SpidevOpenError::Permission { path: path.clone() },
        _ => SpidevOpenError::Open {
            path: path.clone(),
            message: e.to_string(),
        },
    })?;
    let options = SpidevOptions::new()
        .bits_per_word(8)
        .max_speed_hz(cfg.speed_hz)
        .lsb_first(false)
        .mode(SpiModeFlags::SPI_MODE_0)
        .build();
    dev.configure(&options)
        .map_err(|e| SpidevOpenError::Configure {
            path,
            message: e.to_string(),
        })?;
    Ok(dev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_spidev_names_the_fix() {
        let cfg = Amt203Config {
            device_path: "/dev/spidev-polyknee-absent9.9".into(),
            ..Amt203Config::default()
        };
        let e = open_spidev(&cfg).err().expect("no such device here");
        assert_eq!(
            e,
            SpidevOpenError::NoDevice {
                path: cfg.device_path.clone()
            }
        );
        let msg = e.to_string();
        assert!(
            msg.starts_with("no SPI device /dev/spidev-polyknee-absent9.9"),
            "{msg}"
        );
        assert!(msg.contains("dtparam=spi=on"), "{msg}");
        assert!(msg.contains("virtual link"), "{msg}");
    }
}
