//! Where encoder counts come from. The model-level simulation is here; the AMT203-V over SPI
//! (spidev, virtual link) implements the same trait.

use embedded_hal::delay::DelayNs;
use embedded_hal::spi::SpiDevice;
use polyknee_common::amt203::Amt203Config;

use crate::amt203::Amt203;

/// Why a backend gave no reading this period.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncoderReadError {
    /// The simulated encoder has not seen the plant yet.
    #[error("no plant state yet on `polyknee/plant/state`: is polyknee-plant-sim running?")]
    NoTruth,
    /// The AMT203 gave no valid reading (bus or protocol error, after the driver's retries).
    #[error("{0}")]
    Device(String),
}

/// A source of absolute encoder counts.
pub trait EncoderBackend {
    /// Reads the current position, counts (0..counts_per_turn).
    fn read_counts(&mut self) -> Result<u32, EncoderReadError>;
}

/// Model-level AMT203-V: quantises the simulated plant's true linkage angle to
/// `counts_per_turn` (12 bits = 4096), with optional Gaussian noise from a seeded generator.
#[derive(Debug, Clone)]
pub struct SimEncoder {
    counts_per_turn: u32,
    noise_counts: f64,
    rng: u64,
    truth_deg: Option<f64>,
}

impl SimEncoder {
    /// A simulated encoder; `seed` makes the noise reproducible.
    pub fn new(counts_per_turn: u32, noise_counts: f64, seed: u64) -> Self {
        Self {
            counts_per_turn: counts_per_turn.max(1),
            noise_counts,
            rng: seed ^ 0x9E37_79B9_7F4A_7C15,
            truth_deg: None,
        }
    }

    /// Sets the true linkage angle θ4, degrees (from `polyknee/plant/state`).
    pub fn set_truth(&mut self, encoder_deg: f64) {
        if encoder_deg.is_finite() {
            self.truth_deg = Some(encoder_deg);
        }
    }

    /// Forgets the plant's angle (the plant went silent): reads fail with
    /// [`EncoderReadError::NoTruth`] until the next [`SimEncoder::set_truth`].
    pub fn clear_truth(&mut self) {
        self.truth_deg = None;
    }

    fn next_u64(&mut self) -> u64 {
        // splitmix64
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn gaussian(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

impl EncoderBackend for SimEncoder {
    fn read_counts(&mut self) -> Result<u32, EncoderReadError> {
        let deg = self.truth_deg.ok_or(EncoderReadError::NoTruth)?;
        let cpt = f64::from(self.counts_per_turn);
        let mut c = deg.rem_euclid(360.0) / 360.0 * cpt;
        if self.noise_counts > 0.0 {
            c += self.noise_counts * self.gaussian();
        }
        Ok((c.floor().rem_euclid(cpt)) as u32)
    }
}

/// The AMT203-V through its driver on any SPI link (spidev, the virtual link to plant-sim, or
/// the in-process simulated device). Its readings go to the encoder core unfiltered: the core's
/// one plausibility filter judges every encoder path alike (a spike is `IMPLAUSIBLE` there).
pub struct Amt203Backend<SPI, D> {
    driver: Amt203<SPI, D>,
}

impl<SPI: SpiDevice, D: DelayNs> Amt203Backend<SPI, D>
where
    SPI::Error: std::fmt::Display,
{
    /// A backend over `spi`.
    pub fn new(spi: SPI, delay: D, cfg: &Amt203Config) -> Self {
        Self {
            driver: Amt203::new(spi, delay, cfg),
        }
    }

    /// The driver (e.g. to reach a simulated device in a test).
    pub fn driver_mut(&mut self) -> &mut Amt203<SPI, D> {
        &mut self.driver
    }
}

impl<SPI: SpiDevice, D: DelayNs> EncoderBackend for Amt203Backend<SPI, D>
where
    SPI::Error: std::fmt::Display,
{
    fn read_counts(&mut self) -> Result<u32, EncoderReadError> {
        self.driver
            .read_position()
            .map(|c| u32::from(c.get()))
            .map_err(|e| EncoderReadError::Device(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantises_to_12_bits() {
        let mut e = SimEncoder::new(4096, 0.0, 1);
        assert_eq!(e.read_counts(), Err(EncoderReadError::NoTruth));
        e.set_truth(90.0);
        assert_eq!(e.read_counts(), Ok(1024));
        e.set_truth(90.0 + 360.0 / 4096.0 * 0.99);
        assert_eq!(e.read_counts(), Ok(1024));
        e.set_truth(-0.01);
        assert_eq!(e.read_counts(), Ok(4095));
        e.set_truth(f64::NAN); // ignored: keeps the last truth
        assert_eq!(e.read_counts(), Ok(4095));
    }

    #[test]
    fn noise_is_reproducible() {
        let mut a = SimEncoder::new(4096, 2.0, 7);
        let mut b = SimEncoder::new(4096, 2.0, 7);
        a.set_truth(45.0);
        b.set_truth(45.0);
        let va: Vec<u32> = (0..100).map(|_| a.read_counts().unwrap()).collect();
        let vb: Vec<u32> = (0..100).map(|_| b.read_counts().unwrap()).collect();
        assert_eq!(va, vb);
        assert!(va.iter().any(|&c| c != 512));
    }
}
