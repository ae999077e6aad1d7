//! The simulated EPOS4's object dictionary: the subset of CiA 402, EPOS4 Firmware Specification with the maxon DCF's
//! types, access and factory defaults (EPOS4 fw 0x0170), and the storage checks an SDO server
//! makes (existence, access, size, range). Object-specific rules and side effects live in
//! `device_sdo.rs`.

use std::collections::BTreeMap;

use super::frame::{NodeId, PdoNum};
use super::sdo::{SdoAbortCode, SdoData};

/// CANopen basic data types used here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DataType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
}

impl DataType {
    pub(crate) const fn size(self) -> u8 {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 => 4,
        }
    }

    /// The numeric value of `raw` (sign-extended for signed types).
    pub(crate) fn decode(self, raw: u32) -> i64 {
        match self {
            Self::I8 => i64::from(raw as u8 as i8),
            Self::U8 => i64::from(raw as u8),
            Self::I16 => i64::from(raw as u16 as i16),
            Self::U16 => i64::from(raw as u16),
            Self::I32 => i64::from(raw as i32),
            Self::U32 => i64::from(raw),
        }
    }

    /// The raw little-endian bits of `v` (truncated to the type's size).
    pub(crate) fn encode(self, v: i64) -> u32 {
        match self.size() {
            1 => (v as u32) & 0xFF,
            2 => (v as u32) & 0xFFFF,
            _ => v as u32,
        }
    }
}

/// SDO access of an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Access {
    /// Read-only, may change (statusword).
    Ro,
    /// Read-only and constant.
    Const,
    /// Read-write.
    Rw,
}

/// Entry flags.
pub(crate) const MAP: u8 = 0x01;
/// Writable only with the power stage disabled (CiA 402, EPOS4 Firmware Specification, EposLib).
pub(crate) const POFF: u8 = 0x02;

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Entry {
    pub(crate) ty: DataType,
    pub(crate) access: Access,
    pub(crate) raw: u32,
    pub(crate) min: i64,
    pub(crate) max: i64,
    pub(crate) flags: u8,
}

impl Entry {
    pub(crate) fn mappable(&self) -> bool {
        self.flags & MAP != 0
    }
    pub(crate) fn power_off_only(&self) -> bool {
        self.flags & POFF != 0
    }
}

const fn key(index: u16, sub: u8) -> u32 {
    (index as u32) << 8 | sub as u32
}

/// Object values by (index, sub).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ObjectDictionary {
    entries: BTreeMap<u32, Entry>,
}

/// 0x1010:01 signature "save" (ASCII, little-endian).
pub(crate) const SAVE_SIGNATURE: u32 = 0x6576_6173;
/// 0x1011:01 signature "load".
pub(crate) const LOAD_SIGNATURE: u32 = 0x6461_6F6C;
/// COB-ID bit 31: PDO not valid.
pub(crate) const COB_INVALID: u32 = 1 << 31;
/// COB-ID bit 30: no RTR allowed (TPDO).
pub(crate) const COB_NO_RTR: u32 = 1 << 30;

impl ObjectDictionary {
    /// The EPOS4 factory state for node `node` (maxon DCF default values, CiA 301,
    /// §4.5): no heartbeat producer or consumer, no RPDO timeout, mode 1 (PPM), all four
    /// RPDOs valid, TPDO1 only.
    pub(crate) fn factory(node: NodeId) -> Self {
        use Access::{Const, Ro, Rw};
        use DataType::*;
        let n = u32::from(node.get());
        let mut od = Self {
            entries: BTreeMap::new(),
        };
        let mut add = |index: u16,
                       sub: u8,
                       ty: DataType,
                       access: Access,
                       raw: u32,
                       min: i64,
                       max: i64,
                       flags: u8| {
            od.entries.insert(
                key(index, sub),
                Entry {
                    ty,
                    access,
                    raw,
                    min,
                    max,
                    flags,
                },
            );
        };
        let u32max = i64::from(u32::MAX);
        // communication profile
        add(0x1000, 0, U32, Const, 0x0002_0192, 0, u32max, 0); // CiA 402 servo drive
        add(0x1001, 0, U8, Ro, 0, 0, 255, 0);
        add(0x1003, 0, U8, Rw, 0, 0, 0, 0); // write 0 to clear the history
        for s in 1..=5 {
            add(0x1003, s, U32, Ro, 0, 0, u32max, 0);
        }
        add(0x1005, 0, U32, Const, 0x80, 0, u32max, 0);
        add(0x1010, 0, U8, Const, 1, 0, 255, 0);
        add(0x1010, 1, U32, Rw, 1, 0, u32max, 0);
        add(0x1011, 0, U8, Const, 1, 0, 255, 0);
        add(0x1011, 1, U32, Rw, 1, 0, u32max, 0);
        add(0x1014, 0, U32, Ro, 0x80 + n, 0, u32max, 0);
        add(0x1016, 0, U8, Const, 2, 0, 255, 0);
        add(0x1016, 1, U32, Rw, 0, 0, 0x00FF_FFFF, 0); // (node << 16) | time_ms, 0 = off
        add(0x1016, 2, U32, Rw, 0, 0, 0x00FF_FFFF, 0);
        add(0x1017, 0, U16, Rw, 0, 0, 65535, 0); // producer heartbeat time, ms, 0 = off
        add(0x1018, 0, U8, Const, 4, 0, 255, 0);
        add(0x1018, 1, U32, Ro, 0xFB, 0, u32max, 0); // maxon motor ag
        for s in 2..=4 {
            add(0x1018, s, U32, Ro, 0, 0, u32max, 0); // product, revision, serial: not modelled
        }
        add(0x1029, 0, U8, Const, 1, 0, 255, 0);
        add(0x1029, 1, U8, Rw, 0, 0, 2, 0); // communication error → 0 pre-op, 1 none, 2 stopped
        add(0x1200, 0, U8, Const, 2, 0, 255, 0);
        add(0x1200, 1, U32, Ro, 0x600 + n, 0, u32max, 0);
        add(0x1200, 2, U32, Ro, 0x580 + n, 0, u32max, 0);
        for p in PdoNum::ALL {
            let k = p.offset();
            let rx_map: &[u32] = match p {
                PdoNum::P1 => &[0x6040_0010],
                PdoNum::P2 => &[0x6040_0010, 0x6060_0008],
                PdoNum::P3 => &[0x6040_0010, 0x607A_0020],
                PdoNum::P4 => &[0x6040_0010, 0x60FF_0020],
            };
            let tx_map: &[u32] = match p {
                PdoNum::P1 => &[0x6041_0010],
                PdoNum::P2 => &[0x6041_0010, 0x6061_0008],
                PdoNum::P3 => &[0x6041_0010, 0x6064_0020],
                PdoNum::P4 => &[0x6041_0010, 0x606C_0020],
            };
            let tx_cob =
                u32::from(node.tpdo(p)) | COB_NO_RTR | if k == 0 { 0 } else { COB_INVALID };
            add(0x1400 + k, 0, U8, Const, 2, 0, 255, 0);
            add(
                0x1400 + k,
                1,
                U32,
                Rw,
                u32::from(node.rpdo(p)),
                0,
                u32max,
                0,
            );
            add(0x1400 + k, 2, U8, Rw, 255, 0, 255, 0);
            add(0x1800 + k, 0, U8, Const, 3, 0, 255, 0);
            add(0x1800 + k, 1, U32, Rw, tx_cob, 0, u32max, 0);
            add(0x1800 + k, 2, U8, Rw, 255, 0, 255, 0);
            add(0x1800 + k, 3, U16, Rw, 10, 0, 65535, 0); // inhibit time, 100 µs
            for (base, map) in [(0x1600 + k, rx_map), (0x1A00 + k, tx_map)] {
                add(base, 0, U8, Rw, map.len() as u32, 0, 12, 0);
                for s in 1..=12u8 {
                    let v = map.get(usize::from(s) - 1).copied().unwrap_or(0);
                    add(base, s, U32, Rw, v, 0, u32max, 0);
                }
            }
        }
        // maxon specific
        add(0x3001, 1, U32, Rw, 15_000, 0, u32max, POFF); // nominal current, mA
        add(0x3001, 2, U32, Rw, 30_000, 0, u32max, POFF); // output current limit, mA
        add(0x3003, 1, U32, Rw, 1, 1, u32max, POFF); // gear numerator
        add(0x3003, 2, U32, Rw, 1, 1, u32max, POFF); // gear denominator
        add(0x3003, 3, U32, Rw, 100_000, 1, 100_000, 0); // max gear input speed, rpm
        add(0x3003, 4, U32, Rw, 0, 0, 1, POFF);
        // device profile (CiA 402)
        add(0x603F, 0, U16, Ro, 0, 0, 65535, MAP);
        add(0x6040, 0, U16, Rw, 0, 0, 65535, MAP);
        add(0x6041, 0, U16, Ro, 0, 0, 65535, MAP);
        add(0x6007, 0, I16, Rw, 3, 0, 3, 0); // abort connection option: quick stop
        add(0x605A, 0, I16, Rw, 6, 0, 8, 0); // quick stop option: ramp, stay in QSA
        add(0x605B, 0, I16, Rw, 0, 0, 1, 0);
        add(0x605C, 0, I16, Rw, 1, 0, 1, 0);
        add(0x605E, 0, I16, Rw, 2, 0, 2, 0); // fault reaction: quick-stop ramp
        add(0x6060, 0, I8, Rw, 1, -128, 127, MAP); // modes of operation: PPM
        add(0x6061, 0, I8, Ro, 1, -128, 127, MAP);
        add(
            0x6064,
            0,
            I32,
            Ro,
            0,
            i64::from(i32::MIN),
            i64::from(i32::MAX),
            MAP,
        );
        add(
            0x606C,
            0,
            I32,
            Ro,
            0,
            i64::from(i32::MIN),
            i64::from(i32::MAX),
            MAP,
        );
        add(
            0x6077,
            0,
            I16,
            Ro,
            0,
            i64::from(i16::MIN),
            i64::from(i16::MAX),
            MAP,
        );
        add(
            0x607A,
            0,
            I32,
            Rw,
            0,
            i64::from(i32::MIN),
            i64::from(i32::MAX),
            MAP,
        );
        add(0x607F, 0, U32, Rw, 50_000, 1, 50_000, MAP); // max profile velocity, rpm
        add(0x6080, 0, U32, Rw, 50_000, 1, 50_000, MAP); // max motor speed, rpm
        add(0x6083, 0, U32, Rw, 10_000, 1, u32max, MAP); // profile acceleration, rpm/s
        add(0x6084, 0, U32, Rw, 10_000, 1, u32max, MAP); // profile deceleration, rpm/s
        add(0x6085, 0, U32, Rw, 10_000, 1, u32max, MAP); // quick stop deceleration, rpm/s
        add(
            0x60A9,
            0,
            U32,
            Rw,
            0x00B4_4700,
            0x00B4_4700,
            0x00B4_4700,
            POFF,
        ); // rpm only
        add(0x60C2, 0, U8, Const, 2, 0, 255, 0);
        add(0x60C2, 1, U8, Rw, 0, 0, 100, MAP); // interpolation period value, 0 = no RPDO timeout
        add(0x60C2, 2, I8, Rw, 0xFD, -4, -3, MAP); // ×10^-3 s (10^-4 also accepted)
        add(0x60C5, 0, U32, Rw, u32::MAX, 1, u32max, MAP); // max acceleration, rpm/s
        add(0x60FF, 0, I32, Rw, 0, -100_000, 100_000, MAP); // target velocity, rpm
        add(0x6502, 0, U32, Const, 0x0000_03A5, 0, u32max, 0); // PP, PV, HM, CSP, CSV, CST
        od
    }

    pub(crate) fn entry(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.entries.get(&key(index, sub))
    }

    pub(crate) fn has_index(&self, index: u16) -> bool {
        self.entries
            .range(key(index, 0)..=key(index, 0xFF))
            .next()
            .is_some()
    }

    /// Raw value, 0 for an absent entry.
    pub(crate) fn raw(&self, index: u16, sub: u8) -> u32 {
        self.entry(index, sub).map_or(0, |e| e.raw)
    }

    /// Numeric value (sign-extended), 0 for an absent entry.
    pub(crate) fn value(&self, index: u16, sub: u8) -> i64 {
        self.entry(index, sub).map_or(0, |e| e.ty.decode(e.raw))
    }

    /// Stores `raw` without checks (the device's own updates; absent entries are ignored).
    pub(crate) fn set(&mut self, index: u16, sub: u8, raw: u32) {
        if let Some(e) = self.entries.get_mut(&key(index, sub)) {
            e.raw = e.ty.encode(e.ty.decode(raw));
        }
    }

    /// The generic SDO write checks: existence (0x06020000 / 0x06090011), access
    /// (0x06010002), size (0x06070010), range (0x06090030). Returns the raw value to store.
    pub(crate) fn check_write(
        &self,
        index: u16,
        sub: u8,
        data: SdoData,
    ) -> Result<u32, SdoAbortCode> {
        let e = self.lookup(index, sub)?;
        if e.access != Access::Rw {
            return Err(SdoAbortCode::READ_ONLY);
        }
        if data.len() != e.ty.size() {
            return Err(SdoAbortCode::LENGTH_MISMATCH);
        }
        let v = e.ty.decode(data.raw());
        if v < e.min || v > e.max {
            return Err(SdoAbortCode::VALUE_RANGE);
        }
        Ok(e.ty.encode(v))
    }

    /// The entry, or the abort code for a missing index or sub-index.
    pub(crate) fn lookup(&self, index: u16, sub: u8) -> Result<&Entry, SdoAbortCode> {
        match self.entry(index, sub) {
            Some(e) => Ok(e),
            None if self.has_index(index) => Err(SdoAbortCode::NO_SUB_INDEX),
            None => Err(SdoAbortCode::NO_OBJECT),
        }
    }

    /// Copies the values of indices in `lo..=hi` from `from` (NMT resets, 0x1010/0x1011).
    pub(crate) fn restore_range(&mut self, from: &ObjectDictionary, lo: u16, hi: u16) {
        for (k, e) in self.entries.range_mut(key(lo, 0)..=key(hi, 0xFF)) {
            if let Some(src) = from.entries.get(k) {
                e.raw = src.raw;
            }
        }
    }
}
