//! CAN frames over UDP in the cannelloni v2 wire format (cannelloni doc/udp_format.md; mguentner/cannelloni
//! `doc/udp_format.md` and `parser.cpp`), so the real `cannelloni` daemon can bridge our
//! processes to a SocketCAN bus: `cannelloni -I can0 -R 127.0.0.1 -r <bind port> -l <peer port>`.
//!
//! Datagram (big-endian): `version = 2 | op_code (0 DATA) | seq u8 | count u16 | frames…`;
//! each frame: `can_id u32` (bit 31 EFF, 30 RTR, 29 ERR), `len u8` (bit 7 = CAN FD, then a
//! `flags` byte), then `len` data bytes (none for RTR frames). [`decode`] is total: garbage is
//! an `Err`, never a panic. Extended, remote, error and FD frames are framed correctly and
//! skipped (this CANopen subset uses 11-bit data frames only).
//!
//! This module is the codec and the link's configuration, free of I/O; the UDP link itself
//! (`UdpCannelloni`) is in `polyknee-transport`.

use std::net::SocketAddr;

use super::frame::CanFrame;
use polyknee_validate::{ConfigError, relation_error};

/// The only version this codec speaks.
pub const CANNELLONI_VERSION: u8 = 2;
/// op_code of a data datagram (1 = ACK, 2 = NACK are for the SCTP/TCP variants).
pub const OP_DATA: u8 = 0;
/// Bytes of a datagram's header (version, op code, seq, count).
pub const HEADER_LEN: usize = 5;
const EFF_FLAG: u32 = 0x8000_0000;
const RTR_FLAG: u32 = 0x4000_0000;
const ERR_FLAG: u32 = 0x2000_0000;
const FD_FLAG: u8 = 0x80;
/// Receive buffer size, bytes (cannelloni's default buffer is 1600).
pub const MAX_DATAGRAM: usize = 1600;

/// Why a datagram is not a cannelloni v2 data packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CannelloniError {
    /// Shorter than the 5-byte header.
    #[error("cannelloni datagram of {0} bytes is shorter than its 5-byte header")]
    TooShort(usize),
    /// Version byte other than 2.
    #[error("cannelloni datagram has version {0}; only version 2 is supported")]
    BadVersion(u8),
    /// op_code other than DATA.
    #[error("cannelloni datagram has op_code {0}; only 0 (DATA) is accepted over UDP")]
    NotData(u8),
    /// count = 0 (receivers drop these).
    #[error("cannelloni datagram carries no frames (count = 0)")]
    Empty,
    /// A frame header or its data runs past the end.
    #[error("cannelloni datagram truncated in frame {0}")]
    Truncated(u16),
    /// A classic frame with more than 8 or an FD frame with more than 64 data bytes.
    #[error("cannelloni frame {index} has length {len}, beyond the CAN limit")]
    BadLength {
        /// Frame index in the datagram.
        index: u16,
        /// The length byte.
        len: u8,
    },
    /// Bytes left after `count` frames.
    #[error("cannelloni datagram has {0} bytes after its last frame")]
    Trailing(usize),
}

/// A decoded data datagram.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Datagram {
    /// Sequence number (u8, wraps).
    pub seq: u8,
    /// The 11-bit data frames, in order.
    pub frames: Vec<CanFrame>,
    /// Frames that were well-formed but extended, remote, error or CAN FD, and skipped.
    pub skipped: u16,
}

/// Appends a data datagram with `frames` (at most 65535; the rest is not encoded) to `out`.
pub fn encode(seq: u8, frames: &[CanFrame], out: &mut Vec<u8>) {
    let frames = &frames[..frames.len().min(usize::from(u16::MAX))];
    out.push(CANNELLONI_VERSION);
    out.push(OP_DATA);
    out.push(seq);
    out.extend_from_slice(&(frames.len() as u16).to_be_bytes());
    for f in frames {
        out.extend_from_slice(&u32::from(f.id()).to_be_bytes());
        out.push(f.len());
        out.extend_from_slice(f.data());
    }
}

/// Decodes one datagram. Total: any bytes give `Ok` or `Err`.
pub fn decode(buf: &[u8]) -> Result<Datagram, CannelloniError> {
    let [version, op, seq, c0, c1, rest @ ..] = buf else {
        return Err(CannelloniError::TooShort(buf.len()));
    };
    if *version != CANNELLONI_VERSION {
        return Err(CannelloniError::BadVersion(*version));
    }
    if *op != OP_DATA {
        return Err(CannelloniError::NotData(*op));
    }
    let count = u16::from_be_bytes([*c0, *c1]);
    if count == 0 {
        return Err(CannelloniError::Empty);
    }
    let mut frames = Vec::with_capacity(usize::from(count).min(rest.len() / 5));
    let mut skipped = 0u16;
    let mut at = 0usize;
    for index in 0..count {
        let head = rest
            .get(at..at + 5)
            .ok_or(CannelloniError::Truncated(index))?;
        let can_id = u32::from_be_bytes([head[0], head[1], head[2], head[3]]);
        let len_byte = head[4];
        at += 5;
        let fd = len_byte & FD_FLAG != 0;
        let len = len_byte & !FD_FLAG;
        if fd {
            rest.get(at).ok_or(CannelloniError::Truncated(index))?;
            at += 1; // flags
        }
        if (fd && len > 64) || (!fd && len > 8) {
            return Err(CannelloniError::BadLength {
                index,
                len: len_byte,
            });
        }
        let data_len = if can_id & RTR_FLAG != 0 {
            0
        } else {
            usize::from(len)
        };
        let data = rest
            .get(at..at + data_len)
            .ok_or(CannelloniError::Truncated(index))?;
        at += data_len;
        let standard = can_id & (EFF_FLAG | RTR_FLAG | ERR_FLAG) == 0 && can_id <= 0x7FF;
        match (standard && !fd).then(|| CanFrame::new(can_id as u16, data)) {
            Some(Ok(f)) => frames.push(f),
            _ => skipped = skipped.saturating_add(1),
        }
    }
    if at != rest.len() {
        return Err(CannelloniError::Trailing(rest.len() - at));
    }
    Ok(Datagram {
        seq: *seq,
        frames,
        skipped,
    })
}

/// Addresses of a cannelloni UDP link (`polyknee_transport::cannelloni::UdpCannelloni`) (section e.g. `motor.cannelloni`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CannelloniConfig {
    /// Local address to bind, `ip:port` (default `127.0.0.1:20000`).
    pub bind_addr: String,
    /// The peer's address; datagrams go there and only datagrams from there are accepted
    /// (default `127.0.0.1:20001`).
    pub peer_addr: String,
}

impl Default for CannelloniConfig {
    fn default() -> Self {
        Self {
            bind_addr: "127.0.0.1:20000".to_string(),
            peer_addr: "127.0.0.1:20001".to_string(),
        }
    }
}

impl CannelloniConfig {
    /// Checks both addresses parse as `ip:port` and differ.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let parse = |field: &str, v: &str| {
            v.parse::<SocketAddr>().map_err(|_| {
                relation_error(
                    prefix,
                    field,
                    format!("{v:?}"),
                    "an address ip:port, e.g. 127.0.0.1:20000",
                )
            })
        };
        let bind = parse("bind_addr", &self.bind_addr)?;
        let peer = parse("peer_addr", &self.peer_addr)?;
        if bind == peer {
            return Err(relation_error(
                prefix,
                "peer_addr",
                format!("{peer}"),
                "an address different from bind_addr",
            ));
        }
        Ok(())
    }
}
