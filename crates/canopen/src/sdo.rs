//! Expedited SDO (CiA 301): download (write) and upload (read) of up to 4 bytes, and abort.
//! Requests go client → server on 0x600 + n, responses server → client on 0x580 + n; always
//! DLC 8 with zero padding. Layout: byte 0 command specifier, 1–2 index LE, 3 sub-index,
//! 4–7 data LE. Segmented and block transfers are decoded as [`DecodeError::Unsupported`].

use std::fmt;

use super::frame::{CanFrame, CobFunction, DecodeError, NodeId, classify};

/// 1 to 4 bytes of an expedited transfer, little-endian in `raw` (bits above `len` are zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoData {
    len: u8,
    raw: u32,
}

impl SdoData {
    /// `len` bytes (1..=4) of `raw`; higher bits are dropped. `None` for another `len`.
    pub const fn new(len: u8, raw: u32) -> Option<Self> {
        match len {
            1 => Some(Self {
                len,
                raw: raw & 0xFF,
            }),
            2 => Some(Self {
                len,
                raw: raw & 0xFFFF,
            }),
            3 => Some(Self {
                len,
                raw: raw & 0xFF_FFFF,
            }),
            4 => Some(Self { len, raw }),
            _ => None,
        }
    }
    /// UNSIGNED8.
    pub const fn u8(v: u8) -> Self {
        Self {
            len: 1,
            raw: v as u32,
        }
    }
    /// INTEGER8.
    pub const fn i8(v: i8) -> Self {
        Self {
            len: 1,
            raw: v as u8 as u32,
        }
    }
    /// UNSIGNED16.
    pub const fn u16(v: u16) -> Self {
        Self {
            len: 2,
            raw: v as u32,
        }
    }
    /// INTEGER16.
    pub const fn i16(v: i16) -> Self {
        Self {
            len: 2,
            raw: v as u16 as u32,
        }
    }
    /// UNSIGNED32.
    pub const fn u32(v: u32) -> Self {
        Self { len: 4, raw: v }
    }
    /// INTEGER32.
    pub const fn i32(v: i32) -> Self {
        Self {
            len: 4,
            raw: v as u32,
        }
    }
    /// Number of bytes, 1..=4.
    pub const fn len(&self) -> u8 {
        self.len
    }
    /// Always false (an expedited transfer carries at least one byte).
    pub const fn is_empty(&self) -> bool {
        false
    }
    /// The value as unsigned.
    pub const fn raw(&self) -> u32 {
        self.raw
    }
    /// The value sign-extended from `len` bytes.
    pub const fn signed(&self) -> i32 {
        let shift = 32 - 8 * self.len as u32;
        ((self.raw << shift) as i32) >> shift
    }
}

impl fmt::Display for SdoData {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} (0x{:0w$X})",
            self.raw,
            self.raw,
            w = 2 * usize::from(self.len)
        )
    }
}

/// An SDO abort code (u32; EPOS4 Communication Guide Table 6-20).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoAbortCode(pub u32);

impl SdoAbortCode {
    /// Toggle bit not alternated.
    pub const TOGGLE_BIT: Self = Self(0x0503_0000);
    /// SDO protocol timed out.
    pub const TIMEOUT: Self = Self(0x0504_0000);
    /// Command specifier unknown.
    pub const UNKNOWN_COMMAND: Self = Self(0x0504_0001);
    /// Unsupported access.
    pub const UNSUPPORTED_ACCESS: Self = Self(0x0601_0000);
    /// Read of a write-only object.
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    /// Write of a read-only object.
    pub const READ_ONLY: Self = Self(0x0601_0002);
    /// Sub-index cannot be written (sub 0 must be 0 for write access).
    pub const SUB0_MUST_BE_ZERO: Self = Self(0x0601_0003);
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: Self = Self(0x0602_0000);
    /// Object cannot be mapped to a PDO.
    pub const NOT_MAPPABLE: Self = Self(0x0604_0041);
    /// Number and length of mapped objects exceed the PDO length.
    pub const PDO_TOO_LONG: Self = Self(0x0604_0042);
    /// General parameter incompatibility.
    pub const PARAMETER_INCOMPATIBLE: Self = Self(0x0604_0043);
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: Self = Self(0x0607_0010);
    /// Sub-index does not exist.
    pub const NO_SUB_INDEX: Self = Self(0x0609_0011);
    /// Value range of parameter exceeded.
    pub const VALUE_RANGE: Self = Self(0x0609_0030);
    /// General error.
    pub const GENERAL: Self = Self(0x0800_0000);
    /// Data cannot be transferred or stored.
    pub const CANNOT_STORE: Self = Self(0x0800_0020);
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: Self = Self(0x0800_0022);
    /// Wrong NMT state (maxon).
    pub const WRONG_NMT_STATE: Self = Self(0x0F00_FFC0);

    /// Readable meaning.
    pub fn text(self) -> &'static str {
        match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "command specifier unknown",
            0x0504_0004 => "CRC error (block transfer)",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "read of a write-only object",
            0x0601_0002 => "write of a read-only object",
            0x0601_0003 => "sub-index cannot be written (sub-index 0 must be 0 first)",
            0x0601_0004 => "SDO complete access not supported",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to a PDO",
            0x0604_0042 => "number and length of mapped objects exceed the PDO length",
            0x0604_0043 => "general parameter incompatibility",
            0x0604_0047 => "general internal incompatibility",
            0x0606_0000 => "hardware error",
            0x0607_0010 => "data type or length does not match",
            0x0607_0012 => "data type length too high",
            0x0607_0013 => "data type length too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "value range exceeded",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored",
            0x0800_0022 => {
                "data cannot be transferred or stored because of the present device state"
            }
            0x0F00_FFBE => "password incorrect (maxon)",
            0x0F00_FFBF => "illegal command (maxon)",
            0x0F00_FFC0 => "wrong NMT state (maxon)",
            _ => "unknown abort code",
        }
    }
}

impl fmt::Display for SdoAbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "abort 0x{:08X}, {}", self.0, self.text())
    }
}

/// What a client asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoCommand {
    /// Expedited download (write) of 1–4 bytes.
    Download(SdoData),
    /// Upload (read) initiate.
    Upload,
    /// Abort the transfer on this object.
    Abort(SdoAbortCode),
}

/// A client → server SDO frame (0x600 + n).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoRequest {
    /// The server addressed.
    pub node: NodeId,
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The command.
    pub command: SdoCommand,
}

/// What a server answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoReply {
    /// Download confirmed (`60 ii ii ss 00 00 00 00`).
    DownloadAck,
    /// Expedited upload with the value.
    Upload(SdoData),
    /// The server refused.
    Abort(SdoAbortCode),
}

/// A server → client SDO frame (0x580 + n).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoResponse {
    /// The server that answered.
    pub node: NodeId,
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The answer.
    pub reply: SdoReply,
}

/// Byte 0 of an expedited transfer of `len` bytes with size indicated (`base` 0x20 or 0x40).
const fn expedited_cs(base: u8, len: u8) -> u8 {
    base | ((4 - len) << 2) | 0x03
}

/// Decodes the size of an initiate frame (`e`, `s`, `n` bits), `None` for segmented.
fn expedited_len(b0: u8) -> Option<u8> {
    match (b0 & 0x02 != 0, b0 & 0x01 != 0) {
        (true, true) => Some(4 - ((b0 >> 2) & 0x03)),
        (true, false) => Some(4), // size not indicated: treat as 4 bytes
        (false, _) => None,
    }
}

fn layout(cs: u8, index: u16, sub: u8, data: u32) -> [u8; 8] {
    let i = index.to_le_bytes();
    let d = data.to_le_bytes();
    [cs, i[0], i[1], sub, d[0], d[1], d[2], d[3]]
}

/// Common part of both decoders: the node from the id, DLC 8, then (cs, index, sub, data).
fn fields(
    frame: &CanFrame,
    what: &'static str,
    tx: bool,
) -> Result<(NodeId, u8, u16, u8, u32), DecodeError> {
    let node = match (classify(frame.id()), tx) {
        (CobFunction::SdoTx(n), true) | (CobFunction::SdoRx(n), false) => n,
        _ => {
            return Err(DecodeError::WrongId {
                id: frame.id(),
                what,
            });
        }
    };
    if frame.len() != 8 {
        return Err(DecodeError::WrongLength {
            id: frame.id(),
            what,
            got: frame.len(),
            expected: "8",
        });
    }
    let d = frame.raw_data();
    let index = u16::from_le_bytes([d[1], d[2]]);
    let data = u32::from_le_bytes([d[4], d[5], d[6], d[7]]);
    Ok((node, d[0], index, d[3], data))
}

fn unsupported(frame: &CanFrame, what: &'static str, feature: &'static str) -> DecodeError {
    DecodeError::Unsupported {
        id: frame.id(),
        what,
        feature,
    }
}

fn bad_cs(frame: &CanFrame, what: &'static str, cs: u8) -> DecodeError {
    DecodeError::BadField {
        id: frame.id(),
        what,
        field: "command specifier",
        value: u32::from(cs),
    }
}

impl SdoRequest {
    /// Decodes a client → server frame (0x600 + n, DLC 8).
    pub fn parse(frame: &CanFrame) -> Result<Self, DecodeError> {
        const WHAT: &str = "SDO request";
        let (node, cs, index, sub, data) = fields(frame, WHAT, false)?;
        let command = match cs >> 5 {
            1 => match expedited_len(cs).and_then(|n| SdoData::new(n, data)) {
                Some(d) => SdoCommand::Download(d),
                None => return Err(unsupported(frame, WHAT, "segmented download")),
            },
            2 => SdoCommand::Upload,
            4 => SdoCommand::Abort(SdoAbortCode(data)),
            0 | 3 => return Err(unsupported(frame, WHAT, "segmented transfer")),
            5 | 6 => return Err(unsupported(frame, WHAT, "block transfer")),
            _ => return Err(bad_cs(frame, WHAT, cs)),
        };
        Ok(Self {
            node,
            index,
            sub,
            command,
        })
    }

    /// Encodes the request (DLC 8, zero padding).
    pub fn emit(&self) -> CanFrame {
        let (cs, data) = match self.command {
            SdoCommand::Download(d) => (expedited_cs(0x20, d.len()), d.raw()),
            SdoCommand::Upload => (0x40, 0),
            SdoCommand::Abort(code) => (0x80, code.0),
        };
        CanFrame::from_parts(
            self.node.sdo_rx(),
            8,
            layout(cs, self.index, self.sub, data),
        )
    }
}

impl SdoResponse {
    /// Decodes a server → client frame (0x580 + n, DLC 8).
    pub fn parse(frame: &CanFrame) -> Result<Self, DecodeError> {
        const WHAT: &str = "SDO response";
        let (node, cs, index, sub, data) = fields(frame, WHAT, true)?;
        let reply = match cs >> 5 {
            3 => SdoReply::DownloadAck,
            2 => match expedited_len(cs).and_then(|n| SdoData::new(n, data)) {
                Some(d) => SdoReply::Upload(d),
                None => return Err(unsupported(frame, WHAT, "segmented upload")),
            },
            4 => SdoReply::Abort(SdoAbortCode(data)),
            0 | 1 => return Err(unsupported(frame, WHAT, "segmented transfer")),
            5 | 6 => return Err(unsupported(frame, WHAT, "block transfer")),
            _ => return Err(bad_cs(frame, WHAT, cs)),
        };
        Ok(Self {
            node,
            index,
            sub,
            reply,
        })
    }

    /// Encodes the response (DLC 8, zero padding).
    pub fn emit(&self) -> CanFrame {
        let (cs, data) = match self.reply {
            SdoReply::DownloadAck => (0x60, 0),
            SdoReply::Upload(d) => (expedited_cs(0x40, d.len()), d.raw()),
            SdoReply::Abort(code) => (0x80, code.0),
        };
        CanFrame::from_parts(
            self.node.sdo_tx(),
            8,
            layout(cs, self.index, self.sub, data),
        )
    }
}
