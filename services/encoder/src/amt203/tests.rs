//! Driver tests: golden byte scripts (embedded-hal-mock checks the chip-select framing),
//! failure modes on the simulated encoder, and the virtual link over UDP on 127.0.0.1.

use embedded_hal::delay::DelayNs;
use embedded_hal_mock::eh1::delay::NoopDelay;
use embedded_hal_mock::eh1::spi::{Mock, Transaction as T};
use polyknee_common::amt203::{Amt203DeviceConfig, Fault, Seen};
use proptest::prelude::*;

use super::*;

// Datasheet bytes (CUI AMT20 rev 1.14), re-declared rather than imported from the driver.
const NOP: u8 = 0x00;
const RD_POS: u8 = 0x10;
const SET_ZERO: u8 = 0x70;
const WAIT: u8 = 0xA5;
const ZERO_DONE: u8 = 0x80;

/// One chip-select cycle.
fn cs(mosi: u8, miso: u8) -> [T<u8>; 3] {
    [
        T::transaction_start(),
        T::transfer_in_place(vec![mosi], vec![miso]),
        T::transaction_end(),
    ]
}

/// Records every requested delay, ns (no sleeping).
#[derive(Default)]
struct RecordDelay(Vec<u32>);

impl DelayNs for RecordDelay {
    fn delay_ns(&mut self, ns: u32) {
        self.0.push(ns);
    }
}

#[test]
fn reads_position_after_one_wait_byte() {
    let script = [
        cs(NOP, WAIT),
        cs(RD_POS, WAIT),
        cs(NOP, WAIT),
        cs(NOP, RD_POS),
        cs(NOP, 0x0A),
        cs(NOP, 0xBC),
    ]
    .concat();
    let mut enc = Amt203::new(Mock::new(&script), NoopDelay, &Amt203Config::default());
    assert_eq!(enc.read_position(), Ok(Counts(0x0ABC)));
    enc.release().0.done(); // every expected transaction happened, no more
}

#[test]
fn drains_a_stale_echo_before_reading() {
    // an interrupted read left echo + MSB/LSB of 0x321 in the FIFO; they must not be taken
    let script = [
        cs(NOP, RD_POS),
        cs(NOP, 0x03),
        cs(NOP, 0x21),
        cs(NOP, WAIT),
        cs(RD_POS, WAIT),
        cs(NOP, RD_POS),
        cs(NOP, 0x0F),
        cs(NOP, 0xFF),
    ]
    .concat();
    let mut enc = Amt203::new(Mock::new(&script), NoopDelay, &Amt203Config::default());
    assert_eq!(enc.read_position(), Ok(Counts(0x0FFF)));
    enc.release().0.done();
}

#[test]
fn set_zero_script_polls_until_0x80_with_the_eeprom_gap() {
    let script = [
        cs(NOP, WAIT),
        cs(SET_ZERO, WAIT),
        cs(NOP, WAIT),
        cs(NOP, WAIT),
        cs(NOP, ZERO_DONE),
    ]
    .concat();
    let cfg = Amt203Config::default();
    let mut enc = Amt203::new(Mock::new(&script), RecordDelay::default(), &cfg);
    assert_eq!(enc.set_zero(), Ok(()));
    let (mut spi, delay) = enc.release();
    spi.done();
    // 20 µs after the drain byte and the command, 2 ms between confirmation polls
    assert_eq!(delay.0, [20_000, 20_000, 2_000_000, 2_000_000, 2_000_000]);
}

#[test]
fn retries_a_framing_error_from_a_fresh_drain() {
    let script = [
        cs(NOP, WAIT),
        cs(RD_POS, WAIT),
        cs(NOP, RD_POS),
        cs(NOP, 0x5A), // upper nibble set: framing error, the sequence stops here
        cs(NOP, 0x00), // the LSB still queued: drained
        cs(NOP, WAIT),
        cs(RD_POS, WAIT),
        cs(NOP, RD_POS),
        cs(NOP, 0x0A),
        cs(NOP, 0x00),
    ]
    .concat();
    let mut enc = Amt203::new(
        Mock::new(&script),
        RecordDelay::default(),
        &Amt203Config::default(),
    );
    assert_eq!(enc.read_position(), Ok(Counts(0x0A00)));
    assert_eq!(enc.stats().retries, 1);
    let (mut spi, delay) = enc.release();
    spi.done();
    assert!(delay.0.iter().all(|&ns| ns == 20_000)); // the configured gap after every byte
}

fn sim(cfg: &Amt203DeviceConfig) -> Amt203<SimSpi, NoDelay> {
    Amt203::new(
        SimSpi::new(Amt203Device::new(cfg)),
        NoDelay,
        &Amt203Config::default(),
    )
}

#[test]
fn sim_reads_the_angle_quantised_to_12_bits() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    for deg in [0.0, 0.05, 45.0, 123.456, 359.99, -30.0] {
        enc.spi_mut().device_mut().set_angle_deg(deg);
        assert_eq!(
            enc.read_position(),
            Ok(Counts::from_deg(deg).unwrap()),
            "{deg} deg"
        );
    }
    assert_eq!(enc.stats().reads, 6);
}

#[test]
fn stuck_high_bus_fails_bounded_with_a_hint() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    enc.spi_mut().device_mut().set_fault(Fault::StuckMiso(0xFF));
    let e = enc.read_position().unwrap_err();
    assert_eq!(
        e,
        Amt203Error::Protocol(ReadError::NotIdle {
            polls: 17,
            seen: Seen::Every(0xFF)
        })
    );
    assert!(
        e.to_string()
            .contains("check the 5 V supply and the MISO level shifter")
    );
    // 1 try + 2 retries, 17 drain bytes each
    assert_eq!(enc.spi().device().stats().exchanges, 3 * 17);
    assert_eq!(enc.stats().failures, 1);
    enc.spi_mut().device_mut().set_fault(Fault::StuckMiso(0x00));
    assert!(matches!(
        enc.read_position(),
        Err(Amt203Error::Protocol(ReadError::NotIdle {
            seen: Seen::Every(0x00),
            ..
        }))
    ));
}

#[test]
fn never_ready_gives_no_echo_after_bounded_polls() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    enc.spi_mut().device_mut().set_fault(Fault::NeverReady);
    assert_eq!(
        enc.read_position(),
        Err(Amt203Error::Protocol(ReadError::NoEcho { polls: 20 }))
    );
    // each try: 1 drain + the command + 20 polls; the retries drain the same (empty) FIFO
    assert_eq!(enc.spi().device().stats().exchanges, 3 * 22);
    // recovers when the encoder becomes ready: the late replies are drained first
    enc.spi_mut().device_mut().set_fault(Fault::None);
    enc.spi_mut().device_mut().set_angle_deg(200.0);
    assert_eq!(enc.read_position(), Ok(Counts::from_deg(200.0).unwrap()));
}

#[test]
fn stale_fifo_is_drained_not_mistaken_for_an_echo() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    enc.spi_mut().device_mut().set_angle_deg(10.0);
    enc.spi_mut()
        .device_mut()
        .inject_stale(&[RD_POS, 0x0C, 0x34, RD_POS, 0x0C]);
    assert_eq!(enc.read_position(), Ok(Counts::from_deg(10.0).unwrap()));
    assert_eq!(enc.stats().retries, 0);
    assert_eq!(enc.spi().device().fifo_len(), 0);
}

#[test]
fn corrupt_msb_is_a_framing_error() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    enc.spi_mut().device_mut().set_angle_deg(10.0); // MSB 0x00 → 0x50
    enc.spi_mut().device_mut().set_fault(Fault::CorruptMsb);
    assert_eq!(
        enc.read_position(),
        Err(Amt203Error::Protocol(ReadError::Framing { msb: 0x50 }))
    );
}

#[test]
fn set_zero_then_reads_are_relative_after_a_power_cycle() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    enc.spi_mut().device_mut().set_angle_deg(100.0);
    assert_eq!(enc.set_zero(), Ok(()));
    // the datasheet: the new zero is inactive until the encoder is power-cycled
    assert_eq!(enc.read_position(), Ok(Counts::from_deg(100.0).unwrap()));
    enc.spi_mut().device_mut().power_cycle();
    assert_eq!(enc.read_position(), Ok(Counts(0)));
    enc.spi_mut().device_mut().set_angle_deg(110.0);
    let expect = Counts::from_deg(110.0)
        .unwrap()
        .wrapping_sub(Counts::from_deg(100.0).unwrap());
    assert_eq!(enc.read_position(), Ok(expect));
    assert_eq!(expect, Counts(114)); // 10° ≈ 113.8 counts, quantised from both angles
    // below the zero wraps: 90° is 1024 counts, the zero 1137 (100°), 1024 − 1137 = −113
    enc.spi_mut().device_mut().set_angle_deg(90.0);
    assert_eq!(enc.read_position(), Ok(Counts(4096 - 113)));
}

#[test]
fn set_zero_on_a_dead_bus_fails_bounded() {
    let mut enc = sim(&Amt203DeviceConfig::default());
    enc.spi_mut().device_mut().set_fault(Fault::NeverReady);
    assert_eq!(
        enc.set_zero(),
        Err(Amt203Error::Protocol(ReadError::ZeroNotConfirmed {
            polls: 20
        }))
    );
}

#[test]
fn links_reject_transactions_longer_than_one_byte() {
    let mut spi = SimSpi::default();
    let mut two = [RD_POS, NOP];
    assert_eq!(
        spi.transfer_in_place(&mut two),
        Err(SimSpiError::MultiByte { bytes: 2 })
    );
    assert_eq!(spi.device().stats().exchanges, 0);
    let mut one = [NOP];
    assert_eq!(spi.transfer_in_place(&mut one), Ok(()));
    assert_eq!(one, [WAIT]);
    assert!(
        SimSpiError::MultiByte { bytes: 2 }
            .to_string()
            .contains("one transaction per byte")
    );
}

#[path = "udp_tests.rs"]
mod udp_tests;

proptest! {
    /// Any angle, any number of wait bytes: the read is the angle quantised to 12 bits.
    #[test]
    fn sim_read_equals_quantised_angle(deg in -720.0f64..720.0, waits in 0u32..15) {
        let mut enc = sim(&Amt203DeviceConfig { wait_bytes: waits, ..Default::default() });
        enc.spi_mut().device_mut().set_angle_deg(deg);
        prop_assert_eq!(enc.read_position(), Ok(Counts::from_deg(deg).unwrap()));
    }
}

/// One plausibility filter: the same spike reads `IMPLAUSIBLE` (never `NO_READING`) whether
/// it comes from the model-level encoder or from the AMT203 over its SPI driver.
#[test]
fn a_spike_is_flagged_alike_through_the_model_and_the_amt203_paths() {
    use crate::backend::{Amt203Backend, EncoderBackend};
    use crate::core::EncoderCore;
    use polyknee_common::kinematics::FourBar;
    use polyknee_common::msg::encoder_status;
    use polyknee_common::profile::Profile;
    let p = Profile::default();
    let fb = FourBar::new(&p.kinematics).unwrap();
    let good_deg = fb.encoder_deg_from_knee_deg(30.0).unwrap();
    let spike_deg = good_deg + 90.0; // a quarter turn in one period
    let mut amt = Amt203Backend::new(
        SimSpi::new(Amt203Device::new(&Amt203DeviceConfig::default())),
        NoDelay,
        &Amt203Config::default(),
    );
    let mut via_spi = EncoderCore::new(&p).unwrap();
    let mut via_model = EncoderCore::new(&p).unwrap();
    for (tick, deg) in [(0, good_deg), (1, spike_deg), (2, good_deg)] {
        amt.driver_mut().spi_mut().device_mut().set_angle_deg(deg);
        let counts = amt.read_counts().unwrap();
        let model_counts = Counts::from_deg(deg).unwrap().get() as u32;
        assert_eq!(counts, model_counts, "both paths read the same counts");
        let a = via_spi.convert(tick, Some(counts));
        let b = via_model.convert(tick, Some(model_counts));
        assert_eq!(a.status, b.status, "tick {tick}");
        let want = if tick == 1 {
            encoder_status::IMPLAUSIBLE
        } else {
            encoder_status::OK
        };
        assert_eq!(a.status, want, "tick {tick}");
    }
    assert_eq!((via_spi.implausible, via_model.implausible), (1, 1));
}
