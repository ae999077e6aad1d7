//! Delays for the inter-byte gap outside embedded targets.

use embedded_hal::delay::DelayNs;

/// `std::thread::sleep`: on Linux a 20 µs sleep lasts about 20 µs plus ~50 µs of timer slack
/// (embedded-hal 1.0 docs), acceptable for a 5-byte read at 500 Hz. `linux_embedded_hal::Delay` is the
/// same with the `spidev` feature.
#[derive(Debug, Clone, Copy, Default)]
pub struct StdDelay;

impl DelayNs for StdDelay {
    fn delay_ns(&mut self, ns: u32) {
        std::thread::sleep(std::time::Duration::from_nanos(ns.into()));
    }
}

/// No delay: for the virtual link, where each byte's UDP round trip already separates the
/// bytes, and for in-process tests.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDelay;

impl DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}
