//! The datagram codec of the virtual AMT203 link: one UDP request per SPI byte from the encoder
//! service (`VirtualSpi`) to the simulated AMT203 in plant-sim (`Amt203Server`), one reply per
//! request. I/O-free: both sides encode and decode here, and [`serve`] is the whole device side.
//!
//! Every datagram is [`DATAGRAM_LEN`] = 9 bytes:
//!
//! ```text
//! offset 0..2  magic "AM" (0x41 0x4D)
//! offset 2     version 1
//! offset 3     kind: 'Q' (0x51) request, 'R' (0x52) reply
//! offset 4..8  sequence number, u32 little-endian (the reply repeats the request's)
//! offset 8     the byte: MOSI in a request, MISO in a reply
//! ```
//! One datagram is one chip-select cycle. The sequence number lets the host discard late
//! replies after a timeout; the magic, version and kind make garbage and a reflected request
//! decode as errors, never as a byte.

use std::fmt;

use super::device::Amt203Device;

/// Length of every link datagram, bytes.
pub const DATAGRAM_LEN: usize = 9;
/// The first two bytes of every datagram.
pub const MAGIC: [u8; 2] = *b"AM";
/// The format version in byte 2.
pub const VERSION: u8 = 1;
/// Kind byte of a request (host → device).
pub const KIND_REQUEST: u8 = b'Q';
/// Kind byte of a reply (device → host).
pub const KIND_REPLY: u8 = b'R';

/// Why a datagram is not a valid link message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkError {
    /// Not [`DATAGRAM_LEN`] bytes long.
    Length {
        /// Bytes received.
        got: usize,
    },
    /// Wrong magic or version: not from a polyknee AMT203 link.
    Magic {
        /// Bytes 0..3 as received.
        got: [u8; 3],
    },
    /// A request where a reply was expected, or the reverse, or an unknown kind.
    Kind {
        /// The kind byte expected.
        expected: u8,
        /// The kind byte received.
        got: u8,
    },
}

impl fmt::Display for LinkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Length { got } => write!(
                f,
                "AMT203 link datagram of {got} bytes, expected {DATAGRAM_LEN}: not from a \
                 polyknee AMT203 link; check that `virtual_addr` points at plant-sim's AMT203 \
                 server"
            ),
            Self::Magic { got } => write!(
                f,
                "AMT203 link datagram starts {:02X} {:02X} {:02X}, expected 41 4D 01 (\"AM\", \
                 version 1): another program or version is on that port; check `virtual_addr`",
                got[0], got[1], got[2]
            ),
            Self::Kind { expected, got } => write!(
                f,
                "AMT203 link datagram of kind 0x{got:02X}, expected 0x{expected:02X}: a request \
                 and a reply crossed (is `virtual_addr` the encoder's own address?)"
            ),
        }
    }
}

impl std::error::Error for LinkError {}

fn encode(kind: u8, seq: u32, byte: u8) -> [u8; DATAGRAM_LEN] {
    let s = seq.to_le_bytes();
    [
        MAGIC[0], MAGIC[1], VERSION, kind, s[0], s[1], s[2], s[3], byte,
    ]
}

fn decode(kind: u8, d: &[u8]) -> Result<(u32, u8), LinkError> {
    let d: &[u8; DATAGRAM_LEN] = d
        .try_into()
        .map_err(|_| LinkError::Length { got: d.len() })?;
    if d[0..2] != MAGIC || d[2] != VERSION {
        return Err(LinkError::Magic {
            got: [d[0], d[1], d[2]],
        });
    }
    if d[3] != kind {
        return Err(LinkError::Kind {
            expected: kind,
            got: d[3],
        });
    }
    Ok((u32::from_le_bytes([d[4], d[5], d[6], d[7]]), d[8]))
}

/// One SPI byte from the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// Sequence number chosen by the host (it increments per byte).
    pub seq: u32,
    /// The MOSI byte.
    pub mosi: u8,
}

impl Request {
    /// The datagram.
    pub fn encode(&self) -> [u8; DATAGRAM_LEN] {
        encode(KIND_REQUEST, self.seq, self.mosi)
    }

    /// Parses a datagram; any bytes give `Ok` or `Err`, never a panic.
    pub fn decode(datagram: &[u8]) -> Result<Self, LinkError> {
        decode(KIND_REQUEST, datagram).map(|(seq, mosi)| Self { seq, mosi })
    }

    /// The reply to this request carrying `miso`.
    pub fn reply(&self, miso: u8) -> Reply {
        Reply {
            seq: self.seq,
            miso,
        }
    }
}

/// One SPI byte from the device, answering the request with the same `seq`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reply {
    /// The request's sequence number.
    pub seq: u32,
    /// The MISO byte.
    pub miso: u8,
}

impl Reply {
    /// The datagram.
    pub fn encode(&self) -> [u8; DATAGRAM_LEN] {
        encode(KIND_REPLY, self.seq, self.miso)
    }

    /// Parses a datagram; any bytes give `Ok` or `Err`, never a panic.
    pub fn decode(datagram: &[u8]) -> Result<Self, LinkError> {
        decode(KIND_REPLY, datagram).map(|(seq, miso)| Self { seq, miso })
    }
}

/// The device side of the link: decodes a request, exchanges its byte with `device`, and
/// returns the reply datagram. A datagram that is not a request changes nothing.
pub fn serve(device: &mut Amt203Device, datagram: &[u8]) -> Result<[u8; DATAGRAM_LEN], LinkError> {
    let req = Request::decode(datagram)?;
    Ok(req.reply(device.exchange(req.mosi)).encode())
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn golden_datagrams() {
        let req = Request {
            seq: 0x0102_0304,
            mosi: 0x10,
        };
        assert_eq!(
            req.encode(),
            [0x41, 0x4D, 0x01, 0x51, 0x04, 0x03, 0x02, 0x01, 0x10]
        );
        assert_eq!(Request::decode(&req.encode()), Ok(req));
        let rep = req.reply(0xA5);
        assert_eq!(
            rep.encode(),
            [0x41, 0x4D, 0x01, 0x52, 0x04, 0x03, 0x02, 0x01, 0xA5]
        );
        assert_eq!(Reply::decode(&rep.encode()), Ok(rep));
    }

    #[test]
    fn a_reflected_request_is_not_a_reply() {
        let req = Request { seq: 7, mosi: 0x10 }.encode();
        assert_eq!(
            Reply::decode(&req),
            Err(LinkError::Kind {
                expected: KIND_REPLY,
                got: KIND_REQUEST
            })
        );
        assert_eq!(Reply::decode(&[]), Err(LinkError::Length { got: 0 }));
        let mut bad = req;
        bad[2] = 2;
        assert!(matches!(
            Request::decode(&bad),
            Err(LinkError::Magic { .. })
        ));
    }

    #[test]
    fn serve_answers_requests_and_ignores_garbage() {
        let mut dev = Amt203Device::default();
        let out = serve(&mut dev, &Request { seq: 1, mosi: 0x00 }.encode()).unwrap();
        assert_eq!(Reply::decode(&out), Ok(Reply { seq: 1, miso: 0xA5 }));
        assert!(serve(&mut dev, b"hello").is_err());
        assert_eq!(dev.stats().exchanges, 1);
    }

    proptest! {
        /// Any bytes: no panic; a decoded reply is exactly one that was encoded (no byte is
        /// invented from garbage), and the same bytes never decode as both kinds.
        #[test]
        fn decoders_are_total_and_exact(d in proptest::collection::vec(any::<u8>(), 0..16)) {
            let rep = Reply::decode(&d);
            let req = Request::decode(&d);
            if let Ok(r) = rep {
                prop_assert_eq!(&r.encode()[..], &d[..]);
                prop_assert!(req.is_err());
            }
            if let Ok(r) = req {
                prop_assert_eq!(&r.encode()[..], &d[..]);
            }
        }

        /// Near-miss datagrams (valid header, random tail and mutations) too.
        #[test]
        fn mutated_replies_decode_exactly(seq in any::<u32>(), miso in any::<u8>(),
                                          at in 0usize..DATAGRAM_LEN, x in any::<u8>()) {
            let mut d = Reply { seq, miso }.encode();
            d[at] = x;
            match Reply::decode(&d) {
                Ok(r) => prop_assert_eq!(r.encode(), d),
                Err(_) => prop_assert!(at < 4),
            }
        }
    }
}
