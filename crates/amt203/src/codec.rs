//! The AMT203-V byte vocabulary (CUI AMT20 datasheet rev 1.14) and the 12-bit
//! position newtype. Every byte value of the protocol is defined here once, for the host
//! ([`super::PositionRead`]) and the simulated device ([`super::Amt203Device`]) alike.

use super::ReadError;

/// MOSI `nop_a5`: no operation; clocks out the next queued byte, or [`WAIT`] when none is queued.
pub const NOP: u8 = 0x00;
/// MOSI `rd_pos`: read position. Answered by [`WAIT`] until ready, then the echo `0x10`, then
/// the MSB (position bits 11..8) and the LSB (bits 7..0).
pub const RD_POS: u8 = 0x10;
/// MOSI `set_zero_point`: stores the current position as zero in EEPROM; poll with [`NOP`] until
/// [`ZERO_DONE`]. The new zero is used from the next power-on only (datasheet).
pub const SET_ZERO: u8 = 0x70;
/// MISO idle/wait character: nothing is queued (command in progress, or the FIFO is empty).
pub const WAIT: u8 = 0xA5;
/// MISO set-zero success: the offset is stored in EEPROM.
pub const ZERO_DONE: u8 = 0x80;
/// Depth of the AMT203's output FIFO, bytes (datasheet: "it is up to the user to avoid overflow").
pub const FIFO_LEN: usize = 16;
/// Counts per turn of the 12-bit AMT203-V.
pub const COUNTS_PER_TURN: u16 = 4096;
/// One count, degrees (360 / 4096 = 0.087890625°).
pub const DEG_PER_COUNT: f64 = 360.0 / COUNTS_PER_TURN as f64;
/// Bits of the MSB that carry position (bits 11..8); the upper nibble must be zero.
pub const MSB_POSITION_MASK: u8 = 0x0F;

/// The commands the AMT203-V understands (MOSI bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// [`NOP`] (0x00).
    Nop,
    /// [`RD_POS`] (0x10).
    ReadPosition,
    /// [`SET_ZERO`] (0x70).
    SetZero,
}

impl Command {
    /// The MOSI byte of this command.
    pub const fn byte(self) -> u8 {
        match self {
            Self::Nop => NOP,
            Self::ReadPosition => RD_POS,
            Self::SetZero => SET_ZERO,
        }
    }

    /// The command a MOSI byte carries; `None` for bytes the encoder ignores.
    pub const fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            NOP => Some(Self::Nop),
            RD_POS => Some(Self::ReadPosition),
            SET_ZERO => Some(Self::SetZero),
            _ => None,
        }
    }
}

/// A 12-bit absolute position, counts in `0..4096` (0.0879° per count).
///
/// The field is public so tests can write `Counts(0x0ABC)`; every constructor in this module
/// ([`Counts::new`], [`Counts::from_bytes`], [`Counts::from_deg`]) yields values below 4096, and
/// the arithmetic helpers reduce modulo 4096.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Counts(pub u16);

impl Counts {
    /// `Some` for `raw < 4096`, `None` otherwise.
    pub const fn new(raw: u16) -> Option<Self> {
        if raw < COUNTS_PER_TURN {
            Some(Self(raw))
        } else {
            None
        }
    }

    /// The raw count.
    pub const fn get(self) -> u16 {
        self.0
    }

    /// Decodes the MSB/LSB pair that follows the echo: `((msb & 0x0F) << 8) | lsb`.
    /// A non-zero upper nibble of the MSB is a framing error ([`ReadError::Framing`]).
    pub const fn from_bytes(msb: u8, lsb: u8) -> Result<Self, ReadError> {
        if msb & !MSB_POSITION_MASK != 0 {
            return Err(ReadError::Framing { msb });
        }
        Ok(Self(((msb as u16) << 8) | lsb as u16))
    }

    /// The MSB/LSB pair the encoder sends for this position (reduced modulo 4096 first).
    pub const fn to_bytes(self) -> [u8; 2] {
        let c = self.0 % COUNTS_PER_TURN;
        [(c >> 8) as u8, (c & 0xFF) as u8]
    }

    /// Quantises an angle, degrees, as the encoder does: `floor((deg mod 360) / 360 · 4096)`.
    /// `None` for NaN or ±∞. Matches the model-level simulated encoder's quantisation.
    pub fn from_deg(deg: f64) -> Option<Self> {
        if !deg.is_finite() {
            return None;
        }
        let c = (deg.rem_euclid(360.0) / DEG_PER_COUNT).floor();
        // rem_euclid may round up to exactly 360.0; the modulo folds that back to 0
        Some(Self((c as u16) % COUNTS_PER_TURN))
    }

    /// The lower edge of this count's bin, degrees (`counts · 0.087890625°`).
    pub fn to_deg(self) -> f64 {
        f64::from(self.0 % COUNTS_PER_TURN) * DEG_PER_COUNT
    }

    /// `(self − rhs) mod 4096`: a position relative to a zero offset.
    pub const fn wrapping_sub(self, rhs: Self) -> Self {
        let a = (self.0 % COUNTS_PER_TURN) as u32;
        let b = (rhs.0 % COUNTS_PER_TURN) as u32;
        Self(((a + COUNTS_PER_TURN as u32 - b) % COUNTS_PER_TURN as u32) as u16)
    }

    /// The shortest signed step from `prev` to `self`, counts in `-2048..2048` (across the wrap
    /// at 4096 if that is shorter).
    pub const fn step_from(self, prev: Self) -> i16 {
        let d = self.wrapping_sub(prev).0 as i32;
        let half = (COUNTS_PER_TURN / 2) as i32;
        (if d >= half {
            d - COUNTS_PER_TURN as i32
        } else {
            d
        }) as i16
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_bytes_match_the_datasheet() {
        assert_eq!(Command::Nop.byte(), 0x00);
        assert_eq!(Command::ReadPosition.byte(), 0x10);
        assert_eq!(Command::SetZero.byte(), 0x70);
        for c in [Command::Nop, Command::ReadPosition, Command::SetZero] {
            assert_eq!(Command::from_byte(c.byte()), Some(c));
        }
        assert_eq!(Command::from_byte(0xA5), None);
    }

    #[test]
    fn position_bytes_roundtrip_and_reject_high_nibble() {
        assert_eq!(Counts::from_bytes(0x0A, 0xBC), Ok(Counts(0x0ABC)));
        assert_eq!(Counts(0x0ABC).to_bytes(), [0x0A, 0xBC]);
        assert_eq!(Counts(4095).to_bytes(), [0x0F, 0xFF]);
        assert_eq!(
            Counts::from_bytes(0x1A, 0xBC),
            Err(ReadError::Framing { msb: 0x1A })
        );
        assert_eq!(Counts::new(4096), None);
        assert_eq!(Counts::new(4095), Some(Counts(4095)));
    }

    #[test]
    fn quantises_degrees_to_12_bits() {
        assert_eq!(Counts::from_deg(0.0), Some(Counts(0)));
        assert_eq!(Counts::from_deg(90.0), Some(Counts(1024)));
        // one count is 0.087890625°: just below it is still count 0
        assert_eq!(Counts::from_deg(0.0878), Some(Counts(0)));
        assert_eq!(Counts::from_deg(0.0879), Some(Counts(1)));
        assert_eq!(Counts::from_deg(-90.0), Some(Counts(3072)));
        assert_eq!(Counts::from_deg(-1e-300), Some(Counts(0)));
        assert_eq!(Counts::from_deg(f64::NAN), None);
        assert_eq!(Counts(1024).to_deg(), 90.0);
    }

    #[test]
    fn steps_take_the_short_way_round() {
        assert_eq!(Counts(10).step_from(Counts(4090)), 16);
        assert_eq!(Counts(4090).step_from(Counts(10)), -16);
        assert_eq!(Counts(100).wrapping_sub(Counts(200)), Counts(3996));
        assert_eq!(Counts(2048).step_from(Counts(0)), -2048);
    }
}
