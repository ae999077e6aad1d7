//! The simulated AMT203-V, device side: answers byte by byte as the encoder does, from a true
//! angle set by the plant model. No I/O: the caller moves each byte ([`Amt203Device::exchange`]),
//! in-process (`SimSpi` in the encoder crate) or across the UDP link (plant-sim's server).
//!
//! Model (CUI AMT20 datasheet):
//! - full duplex: the MISO byte of an exchange is what was queued *before* its MOSI byte arrived
//!   (the head of the 16-byte output FIFO, or 0xA5 when it is empty);
//! - a command (`rd_pos`, `set_zero_point`) is answered after [`Amt203DeviceConfig::wait_bytes`]
//!   (resp. `zero_wait_bytes`) further exchanges: `rd_pos` queues echo 0x10, MSB, LSB (the
//!   position sampled at that moment); set-zero queues 0x80 and stores the offset in EEPROM;
//! - commands overlap: one sent while another is in progress runs after it;
//! - the EEPROM zero becomes active only at [`Amt203Device::power_cycle`], as on the real part;
//! - bytes beyond the 16-byte FIFO are dropped and counted (the datasheet leaves it undefined).

use std::collections::VecDeque;

use super::codec::{COUNTS_PER_TURN, Command, Counts, FIFO_LEN, RD_POS, WAIT, ZERO_DONE};
use super::config::Amt203DeviceConfig;

/// Injected faults (CUI AMT20 datasheet).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fault {
    /// Healthy.
    #[default]
    None,
    /// MISO stuck at this byte on every exchange (0xFF: unpowered or disconnected with a
    /// pull-up; 0x00: held low). Commands are not processed.
    StuckMiso(u8),
    /// Commands are accepted but never complete: 0xA5 forever.
    NeverReady,
    /// The MSB of every position reply has its upper nibble set (0x50), a framing error.
    CorruptMsb,
}

/// Counters of the simulated device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeviceStats {
    /// Bytes exchanged (chip-select cycles).
    pub exchanges: u64,
    /// Commands accepted (`rd_pos`, `set_zero_point`).
    pub commands: u64,
    /// Reply bytes dropped because the 16-byte FIFO was full.
    pub fifo_overflows: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Pending {
    command: Command,
    waits_left: u32,
}

/// The simulated AMT203-V.
#[derive(Debug, Clone)]
pub struct Amt203Device {
    cfg: Amt203DeviceConfig,
    angle_deg: f64,
    active_zero: Counts,
    eeprom_zero: Counts,
    fifo: VecDeque<u8>,
    pending: VecDeque<Pending>,
    fault: Fault,
    startup_left: u32,
    stats: DeviceStats,
}

impl Default for Amt203Device {
    fn default() -> Self {
        Self::new(&Amt203DeviceConfig::default())
    }
}

impl Amt203Device {
    /// A powered, started device at 0° with a zero offset of 0 and no fault.
    pub fn new(cfg: &Amt203DeviceConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            angle_deg: 0.0,
            active_zero: Counts(0),
            eeprom_zero: Counts(0),
            fifo: VecDeque::with_capacity(FIFO_LEN),
            pending: VecDeque::new(),
            fault: Fault::None,
            startup_left: 0,
            stats: DeviceStats::default(),
        }
    }

    /// Sets the true shaft angle, degrees (any value; taken modulo 360). NaN or ±∞ is ignored:
    /// the device keeps the last finite angle.
    pub fn set_angle_deg(&mut self, angle_deg: f64) {
        if angle_deg.is_finite() {
            self.angle_deg = angle_deg;
        }
    }

    /// The true shaft angle, degrees, as last set.
    pub fn angle_deg(&self) -> f64 {
        self.angle_deg
    }

    /// The position a read completing now would report: the angle quantised to 12 bits, minus
    /// the active zero offset (mod 4096).
    pub fn position(&self) -> Counts {
        let raw = Counts::from_deg(self.angle_deg).unwrap_or_default();
        raw.wrapping_sub(self.active_zero)
    }

    /// The zero offset in use, counts (raw position that reads as 0).
    pub fn zero_offset(&self) -> Counts {
        self.active_zero
    }

    /// The zero offset stored in EEPROM, counts; active from the next [`Self::power_cycle`].
    pub fn stored_zero(&self) -> Counts {
        self.eeprom_zero
    }

    /// Injects a fault (or clears it with [`Fault::None`]).
    pub fn set_fault(&mut self, fault: Fault) {
        self.fault = fault;
    }

    /// The injected fault.
    pub fn fault(&self) -> Fault {
        self.fault
    }

    /// Queues stale bytes in the output FIFO, as an interrupted read leaves them (at most 16
    /// are kept).
    pub fn inject_stale(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.push(b);
        }
    }

    /// True while the encoder is starting up after [`Self::power_cycle`]: it answers 0xA5 and
    /// ignores commands for `startup_bytes` more exchanges (a stuck MISO does not count).
    pub fn is_starting(&self) -> bool {
        self.startup_left > 0
    }

    /// Bytes waiting in the output FIFO.
    pub fn fifo_len(&self) -> usize {
        self.fifo.len()
    }

    /// Counters.
    pub fn stats(&self) -> DeviceStats {
        self.stats
    }

    /// Power off and on: the FIFO and commands in progress are lost, the EEPROM zero becomes
    /// active, and the next `startup_bytes` exchanges answer 0xA5 and ignore commands.
    pub fn power_cycle(&mut self) {
        self.fifo.clear();
        self.pending.clear();
        self.active_zero = self.eeprom_zero;
        self.startup_left = self.cfg.startup_bytes;
    }

    /// One chip-select cycle: clocks `mosi` in and returns the MISO byte clocked out.
    pub fn exchange(&mut self, mosi: u8) -> u8 {
        self.stats.exchanges += 1;
        if let Fault::StuckMiso(b) = self.fault {
            return b;
        }
        if self.startup_left > 0 {
            self.startup_left -= 1;
            return WAIT;
        }
        // full duplex: what goes out was queued before this byte arrived
        let miso = self.fifo.pop_front().unwrap_or(WAIT);
        if let Some(head) = self.pending.front_mut() {
            head.waits_left = head.waits_left.saturating_sub(1);
        }
        match Command::from_byte(mosi) {
            Some(c @ (Command::ReadPosition | Command::SetZero)) => {
                self.stats.commands += 1;
                let waits_left = if c == Command::SetZero {
                    self.cfg.zero_wait_bytes
                } else {
                    self.cfg.wait_bytes
                };
                self.pending.push_back(Pending {
                    command: c,
                    waits_left,
                });
            }
            Some(Command::Nop) | None => {}
        }
        self.settle();
        miso
    }

    /// Completes every command at the head whose wait is over.
    fn settle(&mut self) {
        if self.fault == Fault::NeverReady {
            return;
        }
        while let Some(head) = self.pending.front().copied() {
            if head.waits_left > 0 {
                break;
            }
            self.pending.pop_front();
            match head.command {
                Command::ReadPosition => {
                    let [mut msb, lsb] = self.position().to_bytes();
                    if self.fault == Fault::CorruptMsb {
                        msb |= 0x50;
                    }
                    self.push(RD_POS);
                    self.push(msb);
                    self.push(lsb);
                }
                Command::SetZero => {
                    let raw = Counts::from_deg(self.angle_deg).unwrap_or_default();
                    self.eeprom_zero = Counts(raw.0 % COUNTS_PER_TURN);
                    self.push(ZERO_DONE);
                }
                Command::Nop => {}
            }
        }
    }

    fn push(&mut self, byte: u8) {
        if self.fifo.len() < FIFO_LEN {
            self.fifo.push_back(byte);
        } else {
            self.stats.fifo_overflows += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::NOP;

    fn script(dev: &mut Amt203Device, mosi: &[u8]) -> Vec<u8> {
        mosi.iter().map(|&b| dev.exchange(b)).collect()
    }

    #[test]
    fn answers_rd_pos_after_the_configured_wait_bytes() {
        let mut dev = Amt203Device::new(&Amt203DeviceConfig {
            wait_bytes: 1,
            ..Amt203DeviceConfig::default()
        });
        dev.set_angle_deg(241.6); // floor(241.6 / 0.087890625) = 2748 = 0x0ABC
        let miso = script(&mut dev, &[NOP, RD_POS, NOP, NOP, NOP, NOP, NOP]);
        assert_eq!(miso, [WAIT, WAIT, WAIT, RD_POS, 0x0A, 0xBC, WAIT]);
        assert_eq!(dev.stats().commands, 1);
    }

    #[test]
    fn zero_wait_bytes_echo_on_the_next_exchange() {
        let mut dev = Amt203Device::new(&Amt203DeviceConfig {
            wait_bytes: 0,
            ..Amt203DeviceConfig::default()
        });
        dev.set_angle_deg(90.0);
        assert_eq!(
            script(&mut dev, &[RD_POS, NOP, NOP, NOP]),
            [WAIT, RD_POS, 0x04, 0x00]
        );
    }

    #[test]
    fn overlapped_commands_queue_in_order() {
        let mut dev = Amt203Device::new(&Amt203DeviceConfig {
            wait_bytes: 0,
            ..Amt203DeviceConfig::default()
        });
        dev.set_angle_deg(90.0);
        // a second rd_pos in place of the MSB nop (allowed by the datasheet)
        let miso = script(&mut dev, &[RD_POS, NOP, RD_POS, NOP, NOP, NOP, NOP]);
        assert_eq!(miso, [WAIT, RD_POS, 0x04, 0x00, RD_POS, 0x04, 0x00]);
    }

    #[test]
    fn set_zero_is_stored_and_active_only_after_power_cycle() {
        let mut dev = Amt203Device::default();
        dev.set_angle_deg(90.0);
        let cfg = Amt203DeviceConfig::default();
        let mut mosi = vec![super::super::codec::SET_ZERO];
        mosi.extend(std::iter::repeat_n(NOP, cfg.zero_wait_bytes as usize + 1));
        let miso = script(&mut dev, &mosi);
        assert_eq!(miso.last(), Some(&ZERO_DONE));
        assert_eq!(dev.stored_zero(), Counts(1024));
        assert_eq!(dev.position(), Counts(1024)); // old zero until the power cycle
        dev.power_cycle();
        assert_eq!(dev.position(), Counts(0));
        dev.set_angle_deg(80.0);
        assert_eq!(dev.position(), Counts::from_deg(-10.0).unwrap());
    }

    #[test]
    fn faults_and_fifo_overflow() {
        let mut dev = Amt203Device::default();
        dev.set_fault(Fault::StuckMiso(0xFF));
        assert_eq!(script(&mut dev, &[RD_POS, NOP, NOP]), [0xFF; 3]);
        dev.set_fault(Fault::NeverReady);
        let mut mosi = vec![RD_POS];
        mosi.extend([NOP; 50]);
        assert!(script(&mut dev, &mosi).iter().all(|&b| b == WAIT));
        dev.set_fault(Fault::None);
        dev.power_cycle();
        dev.inject_stale(&[0x55; 20]);
        assert_eq!(dev.fifo_len(), FIFO_LEN);
        assert_eq!(dev.stats().fifo_overflows, 4);
        assert!(dev.angle_deg() == 0.0);
        dev.set_angle_deg(f64::NAN);
        assert_eq!(dev.angle_deg(), 0.0);
    }

    #[test]
    fn startup_answers_wait_and_ignores_commands() {
        let mut dev = Amt203Device::new(&Amt203DeviceConfig {
            wait_bytes: 0,
            startup_bytes: 3,
            ..Amt203DeviceConfig::default()
        });
        dev.power_cycle();
        assert_eq!(script(&mut dev, &[RD_POS, NOP, NOP, NOP]), [WAIT; 4]);
        assert_eq!(dev.stats().commands, 0);
    }
}
