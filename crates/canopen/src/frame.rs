//! CAN 2.0A frames (11-bit identifier, 0–8 data bytes) and the COB-IDs of the CANopen
//! predefined connection set (CiA 301, EPOS4 Communication Guide Table 3-13).

use std::fmt;

/// Largest 11-bit identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// COB-ID of the NMT command (host → all nodes).
pub const NMT_COB_ID: u16 = 0x000;
/// COB-ID of SYNC (host → all nodes; EPOS4 0x1005 = 0x80, const).
pub const SYNC_COB_ID: u16 = 0x080;

/// A classic CAN data frame with an 11-bit identifier. Invariants (kept by every constructor):
/// `id <= 0x7FF`, `len <= 8`, and the bytes after `len` are zero, so `==` compares frames as a
/// bus would.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

/// A frame or node-ID that cannot exist on a CANopen bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit 11 bits.
    #[error("CAN identifier 0x{0:X} does not fit 11 bits (0x000..=0x7FF)")]
    IdTooLarge(u32),
    /// More than 8 data bytes.
    #[error("CAN payload of {0} bytes is longer than 8 bytes")]
    TooLong(usize),
    /// A CANopen node-ID outside 1..=127.
    #[error("CANopen node-ID {0} is outside 1..=127")]
    BadNodeId(u8),
}

impl CanFrame {
    /// A frame with identifier `id` (≤ 0x7FF) and `data` (≤ 8 bytes).
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        if id > MAX_STANDARD_ID {
            return Err(FrameError::IdTooLarge(u32::from(id)));
        }
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// For codecs that build known-good frames: masks `id` to 11 bits, clamps `len` to 8 and
    /// zeroes the bytes after `len` (never panics).
    pub(crate) fn from_parts(id: u16, len: u8, mut data: [u8; 8]) -> Self {
        let len = len.min(8);
        for b in data.iter_mut().skip(usize::from(len)) {
            *b = 0;
        }
        Self {
            id: id & MAX_STANDARD_ID,
            len,
            data,
        }
    }

    /// The 11-bit identifier (COB-ID).
    pub fn id(&self) -> u16 {
        self.id
    }

    /// Number of data bytes (DLC), 0..=8.
    pub fn len(&self) -> u8 {
        self.len
    }

    /// True for a frame without data bytes (SYNC).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data bytes, `len()` of them.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// All 8 data bytes; those after `len()` are zero.
    pub fn raw_data(&self) -> [u8; 8] {
        self.data
    }
}

/// candump's compact form, `601#2F60600009000000` (id in 3 hex digits, data in hex; `080#` for
/// an empty frame).
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// A CANopen node-ID, 1..=127.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

/// One of the four PDOs of each direction of the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PdoNum {
    /// PDO 1 (TPDO 0x180 + n, RPDO 0x200 + n; parameters 0x1800/0x1A00, 0x1400/0x1600).
    P1,
    /// PDO 2 (0x280 / 0x300 + n).
    P2,
    /// PDO 3 (0x380 / 0x400 + n).
    P3,
    /// PDO 4 (0x480 / 0x500 + n).
    P4,
}

impl PdoNum {
    /// All four, in order.
    pub const ALL: [PdoNum; 4] = [PdoNum::P1, PdoNum::P2, PdoNum::P3, PdoNum::P4];

    /// 0 for PDO 1 … 3 for PDO 4 (the offset of its parameter objects, 0x1400 + k).
    pub const fn offset(self) -> u16 {
        match self {
            PdoNum::P1 => 0,
            PdoNum::P2 => 1,
            PdoNum::P3 => 2,
            PdoNum::P4 => 3,
        }
    }
}

impl NodeId {
    /// A node-ID in 1..=127.
    pub const fn new(n: u8) -> Result<Self, FrameError> {
        if n >= 1 && n <= 127 {
            Ok(Self(n))
        } else {
            Err(FrameError::BadNodeId(n))
        }
    }

    /// The number, 1..=127.
    pub const fn get(self) -> u8 {
        self.0
    }

    const fn n(self) -> u16 {
        self.0 as u16
    }

    /// EMCY, drive → host: 0x080 + n.
    pub const fn emcy(self) -> u16 {
        0x080 + self.n()
    }

    /// TPDO k, drive → host: 0x180 / 0x280 / 0x380 / 0x480 + n.
    pub const fn tpdo(self, pdo: PdoNum) -> u16 {
        0x180 + 0x100 * pdo.offset() + self.n()
    }

    /// RPDO k, host → drive: 0x200 / 0x300 / 0x400 / 0x500 + n.
    pub const fn rpdo(self, pdo: PdoNum) -> u16 {
        0x200 + 0x100 * pdo.offset() + self.n()
    }

    /// SDO server → client ("Tx SDO", the drive's responses): 0x580 + n.
    pub const fn sdo_tx(self) -> u16 {
        0x580 + self.n()
    }

    /// SDO client → server ("Rx SDO", the host's requests): 0x600 + n.
    pub const fn sdo_rx(self) -> u16 {
        0x600 + self.n()
    }

    /// Heartbeat and boot-up: 0x700 + n.
    pub const fn heartbeat(self) -> u16 {
        0x700 + self.n()
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}", self.0)
    }
}

/// What a COB-ID means in the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CobFunction {
    /// 0x000.
    Nmt,
    /// 0x080.
    Sync,
    /// 0x080 + n.
    Emcy(NodeId),
    /// 0x180/0x280/0x380/0x480 + n.
    Tpdo(PdoNum, NodeId),
    /// 0x200/0x300/0x400/0x500 + n.
    Rpdo(PdoNum, NodeId),
    /// 0x580 + n.
    SdoTx(NodeId),
    /// 0x600 + n.
    SdoRx(NodeId),
    /// 0x700 + n.
    Heartbeat(NodeId),
    /// Anything else (LSS 0x7E4/0x7E5, time stamp 0x100, reserved ids).
    Other,
}

/// Classifies an identifier by its function code (bits 10..7) and node (bits 6..0).
pub fn classify(id: u16) -> CobFunction {
    let fc = (id >> 7) & 0x0F;
    let node = (id & 0x7F) as u8;
    let Ok(n) = NodeId::new(node) else {
        return match id {
            NMT_COB_ID => CobFunction::Nmt,
            SYNC_COB_ID => CobFunction::Sync,
            _ => CobFunction::Other,
        };
    };
    match fc {
        1 => CobFunction::Emcy(n),
        3 => CobFunction::Tpdo(PdoNum::P1, n),
        4 => CobFunction::Rpdo(PdoNum::P1, n),
        5 => CobFunction::Tpdo(PdoNum::P2, n),
        6 => CobFunction::Rpdo(PdoNum::P2, n),
        7 => CobFunction::Tpdo(PdoNum::P3, n),
        8 => CobFunction::Rpdo(PdoNum::P3, n),
        9 => CobFunction::Tpdo(PdoNum::P4, n),
        10 => CobFunction::Rpdo(PdoNum::P4, n),
        11 => CobFunction::SdoTx(n),
        12 => CobFunction::SdoRx(n),
        14 => CobFunction::Heartbeat(n),
        _ => CobFunction::Other,
    }
}

/// Why a frame could not be decoded as the message asked for. Decoders check the identifier,
/// then the length, then the content; they never panic.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The identifier belongs to another service or node.
    #[error("frame {id:03X} is not a {what} frame")]
    WrongId {
        /// The frame's identifier.
        id: u16,
        /// The message that was expected.
        what: &'static str,
    },
    /// The DLC does not match the message.
    #[error("{what} frame {id:03X} has {got} data bytes; expected {expected}")]
    WrongLength {
        /// The frame's identifier.
        id: u16,
        /// The message that was expected.
        what: &'static str,
        /// The DLC received.
        got: u8,
        /// The DLC(s) allowed, e.g. `"8"` or `"0 or 1"`.
        expected: &'static str,
    },
    /// A field holds a value the message does not define.
    #[error("{what} frame {id:03X}: {field} = 0x{value:X} is not defined")]
    BadField {
        /// The frame's identifier.
        id: u16,
        /// The message.
        what: &'static str,
        /// The field.
        field: &'static str,
        /// Its value.
        value: u32,
    },
    /// A well-formed message of a kind this subset does not implement (segmented SDO).
    #[error("{what} frame {id:03X}: {feature} is not supported by this CANopen subset")]
    Unsupported {
        /// The frame's identifier.
        id: u16,
        /// The message.
        what: &'static str,
        /// The feature, e.g. `"segmented transfer"`.
        feature: &'static str,
    },
}

/// Checks the identifier and the exact DLC (the first two checks of every decoder).
pub(crate) fn expect(
    frame: &CanFrame,
    id: u16,
    len: u8,
    what: &'static str,
    expected: &'static str,
) -> Result<(), DecodeError> {
    if frame.id() != id {
        return Err(DecodeError::WrongId {
            id: frame.id(),
            what,
        });
    }
    if frame.len() != len {
        return Err(DecodeError::WrongLength {
            id: frame.id(),
            what,
            got: frame.len(),
            expected,
        });
    }
    Ok(())
}
