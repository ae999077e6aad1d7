//! PDO mapping and the three PDOs of the recommended schedule (CiA 301):
//!
//! | PDO | COB-ID | mapping | bytes |
//! |---|---|---|---|
//! | RPDO1 | 0x200 + n | 0x60400010 controlword, 0x60FF0020 target velocity (rpm) | 6 |
//! | TPDO1 | 0x180 + n | 0x60410010 statusword, 0x606C0020 velocity actual (rpm) | 6 |
//! | TPDO2 | 0x280 + n | 0x60640020 position (inc), 0x60770010 torque (‰), 0x603F0010 error code | 8 |
//!
//! The layout exists once: the typed codecs below pack through the same [`pack`]/[`unpack`]
//! and mapping constants that the host writes to the drive and the simulated drive reads from
//! its object dictionary.

use super::cia402::{Controlword, Statusword};
use super::frame::{CanFrame, DecodeError, NodeId, PdoNum};

/// One mapping entry `index << 16 | sub << 8 | bit_length` (0x1600:1.., 0x1A00:1..).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MapEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length in bits (8, 16, 24 or 32 here).
    pub bits: u8,
}

impl MapEntry {
    /// From the u32 written to a mapping object.
    pub const fn from_raw(raw: u32) -> Self {
        Self {
            index: (raw >> 16) as u16,
            sub: (raw >> 8) as u8,
            bits: raw as u8,
        }
    }

    /// The u32 written to a mapping object.
    pub const fn raw(self) -> u32 {
        (self.index as u32) << 16 | (self.sub as u32) << 8 | self.bits as u32
    }

    /// Length in bytes, if byte-aligned and 1..=4 bytes.
    pub const fn bytes(self) -> Option<usize> {
        match self.bits {
            8 => Some(1),
            16 => Some(2),
            24 => Some(3),
            32 => Some(4),
            _ => None,
        }
    }
}

const fn entry(raw: u32) -> MapEntry {
    MapEntry::from_raw(raw)
}

/// RPDO1: controlword, target velocity.
pub const RPDO1_MAP: [MapEntry; 2] = [entry(0x6040_0010), entry(0x60FF_0020)];
/// TPDO1: statusword, velocity actual value.
pub const TPDO1_MAP: [MapEntry; 2] = [entry(0x6041_0010), entry(0x606C_0020)];
/// TPDO2: position actual value, torque actual value, error code.
pub const TPDO2_MAP: [MapEntry; 3] = [entry(0x6064_0020), entry(0x6077_0010), entry(0x603F_0010)];

/// Total length of a mapping in bytes, `None` if an entry is not byte-aligned or the total
/// exceeds 8 bytes.
pub fn map_len(map: &[MapEntry]) -> Option<usize> {
    let mut total = 0usize;
    for e in map {
        total += e.bytes()?;
    }
    (total <= 8).then_some(total)
}

/// Packs `values[i]` (raw, little-endian, low bytes used) for `map[i]` into a frame with id
/// `id`. `None` if the mapping is invalid or `values` is shorter than `map`.
pub fn pack(id: u16, map: &[MapEntry], values: &[u32]) -> Option<CanFrame> {
    let len = map_len(map)?;
    if values.len() < map.len() {
        return None;
    }
    let mut data = [0u8; 8];
    let mut at = 0usize;
    for (e, v) in map.iter().zip(values) {
        let n = e.bytes()?;
        data[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
        at += n;
    }
    Some(CanFrame::from_parts(id, len as u8, data))
}

/// Unpacks a payload of exactly the mapping's length into `out[i]` (zero-extended raw values).
/// Returns the number of entries, or `None` for a wrong length or an invalid mapping.
pub fn unpack(map: &[MapEntry], payload: &[u8], out: &mut [u32]) -> Option<usize> {
    if map_len(map)? != payload.len() || out.len() < map.len() {
        return None;
    }
    let mut at = 0usize;
    for (e, o) in map.iter().zip(out.iter_mut()) {
        let n = e.bytes()?;
        let mut b = [0u8; 4];
        b[..n].copy_from_slice(&payload[at..at + n]);
        *o = u32::from_le_bytes(b);
        at += n;
    }
    Some(map.len())
}

fn typed_parse<const N: usize>(
    frame: &CanFrame,
    id: u16,
    map: &[MapEntry; N],
    what: &'static str,
    expected: &'static str,
) -> Result<[u32; N], DecodeError> {
    if frame.id() != id {
        return Err(DecodeError::WrongId {
            id: frame.id(),
            what,
        });
    }
    let mut out = [0u32; N];
    unpack(map, frame.data(), &mut out).ok_or(DecodeError::WrongLength {
        id: frame.id(),
        what,
        got: frame.len(),
        expected,
    })?;
    Ok(out)
}

fn typed_emit(id: u16, map: &[MapEntry], values: &[u32]) -> CanFrame {
    // the constant maps are valid and `values` matches them, so `pack` cannot fail; the
    // fallback keeps this total anyway
    pack(id, map, values).unwrap_or_else(|| CanFrame::from_parts(id, 0, [0; 8]))
}

/// RPDO1 `200+n#` (6 bytes): controlword, target velocity in motor rpm (0x60A9 = rpm).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rpdo1 {
    /// The drive addressed.
    pub node: NodeId,
    /// 0x6040.
    pub controlword: Controlword,
    /// 0x60FF, motor rpm.
    pub target_velocity_rpm: i32,
}

impl Rpdo1 {
    /// Decodes `200+n#` with exactly 6 bytes, for `node`.
    pub fn parse(frame: &CanFrame, node: NodeId) -> Result<Self, DecodeError> {
        let v = typed_parse(frame, node.rpdo(PdoNum::P1), &RPDO1_MAP, "RPDO1", "6")?;
        Ok(Self {
            node,
            controlword: Controlword(v[0] as u16),
            target_velocity_rpm: v[1] as i32,
        })
    }

    /// Encodes `200+n#` (6 bytes).
    pub fn emit(&self) -> CanFrame {
        typed_emit(
            self.node.rpdo(PdoNum::P1),
            &RPDO1_MAP,
            &[
                u32::from(self.controlword.0),
                self.target_velocity_rpm as u32,
            ],
        )
    }
}

/// TPDO1 `180+n#` (6 bytes): statusword, velocity actual value in motor rpm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Tpdo1 {
    /// The producer.
    pub node: NodeId,
    /// 0x6041.
    pub statusword: Statusword,
    /// 0x606C, motor rpm.
    pub velocity_actual_rpm: i32,
}

impl Tpdo1 {
    /// Decodes `180+n#` with exactly 6 bytes, from `node`.
    pub fn parse(frame: &CanFrame, node: NodeId) -> Result<Self, DecodeError> {
        let v = typed_parse(frame, node.tpdo(PdoNum::P1), &TPDO1_MAP, "TPDO1", "6")?;
        Ok(Self {
            node,
            statusword: Statusword(v[0] as u16),
            velocity_actual_rpm: v[1] as i32,
        })
    }

    /// Encodes `180+n#` (6 bytes).
    pub fn emit(&self) -> CanFrame {
        typed_emit(
            self.node.tpdo(PdoNum::P1),
            &TPDO1_MAP,
            &[
                u32::from(self.statusword.0),
                self.velocity_actual_rpm as u32,
            ],
        )
    }
}

/// TPDO2 `280+n#` (8 bytes): position actual (increments), torque actual (‰ of 0x6076),
/// error code (0x603F).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Tpdo2 {
    /// The producer.
    pub node: NodeId,
    /// 0x6064, increments at the motor shaft.
    pub position_actual_inc: i32,
    /// 0x6077, per mille of the motor rated torque 0x6076.
    pub torque_actual_permille: i16,
    /// 0x603F, the last device error (0 = none).
    pub error_code: u16,
}

impl Tpdo2 {
    /// Decodes `280+n#` with exactly 8 bytes, from `node`.
    pub fn parse(frame: &CanFrame, node: NodeId) -> Result<Self, DecodeError> {
        let v = typed_parse(frame, node.tpdo(PdoNum::P2), &TPDO2_MAP, "TPDO2", "8")?;
        Ok(Self {
            node,
            position_actual_inc: v[0] as i32,
            torque_actual_permille: v[1] as u16 as i16,
            error_code: v[2] as u16,
        })
    }

    /// Encodes `280+n#` (8 bytes).
    pub fn emit(&self) -> CanFrame {
        typed_emit(
            self.node.tpdo(PdoNum::P2),
            &TPDO2_MAP,
            &[
                self.position_actual_inc as u32,
                u32::from(self.torque_actual_permille as u16),
                u32::from(self.error_code),
            ],
        )
    }
}
