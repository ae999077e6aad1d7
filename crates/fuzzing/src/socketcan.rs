//! SocketCAN target: raw kernel `can_frame` structs through the `socketcan` crate's decoding
//! into the motor service's [`frame_from_socketcan`] ([`socketcan_frame`]).

use polyknee_transport::socketcan::{SkippedFrame, frame_from_socketcan};
use socketcan::{EmbeddedFrame, StandardId};

use crate::input::Input;

/// `can_id` flag: extended (29-bit) frame (`linux/can.h` `CAN_EFF_FLAG`).
const EFF: u32 = 0x8000_0000;
/// `can_id` flag: remote transmission request (`CAN_RTR_FLAG`).
const RTR: u32 = 0x4000_0000;
/// `can_id` flag: error frame (`CAN_ERR_FLAG`).
const ERR: u32 = 0x2000_0000;
/// The identifier bits of an extended frame and the class bits of an error frame.
const EFF_MASK: u32 = 0x1FFF_FFFF;
/// The identifier bits of a standard frame.
const SFF_MASK: u32 = 0x7FF;

/// Target `socketcan_frame`: a sequence of raw `can_frame` structs (14 bytes each: `can_id`
/// little-endian with its EFF/RTR/ERR flags, `len`, `len8_dlc`, 8 data bytes), as `read(2)`
/// on a CAN_RAW socket fills them, each turned into a `socketcan::CanFrame` (as
/// `CanSocket::read_frame` does) and through `frame_from_socketcan`.
///
/// Invariants (the expected result is computed from the raw struct here, independently of
/// both decoders): never a panic; a frame with the error flag is `SkippedFrame::Error` with
/// its class bits; else one with the RTR flag is `SkippedFrame::Remote`; else one with the
/// EFF flag is `SkippedFrame::Extended` with its 29-bit identifier; else it is accepted with
/// identifier `can_id & 0x7FF`, length `min(len, 8)` and exactly the first bytes of the
/// data; and an accepted frame built again through `socketcan::CanFrame::new` (as the
/// transport's `send` does) decodes to the same frame.
pub fn socketcan_frame(data: &[u8]) {
    let mut inp = Input::new(data);
    while !inp.is_empty() {
        let mut raw = socketcan::frame::can_frame_default();
        raw.can_id = inp.u32();
        raw.can_dlc = inp.u8();
        raw.len8_dlc = inp.u8();
        let bytes = inp.bytes(8);
        raw.data[..bytes.len()].copy_from_slice(bytes);
        let (id, len, payload) = (raw.can_id, raw.can_dlc, raw.data);
        let frame = socketcan::CanFrame::from(raw);
        let got = frame_from_socketcan(&frame);
        if id & ERR != 0 {
            assert_eq!(
                got,
                Err(SkippedFrame::Error(id & EFF_MASK)),
                "invariant `an error frame is rejected`: can_id 0x{id:08X}"
            );
        } else if id & RTR != 0 {
            let want = if id & EFF != 0 {
                id & EFF_MASK
            } else {
                id & SFF_MASK
            };
            assert_eq!(
                got,
                Err(SkippedFrame::Remote(want)),
                "invariant `a remote frame is rejected`: can_id 0x{id:08X}"
            );
        } else if id & EFF != 0 {
            assert_eq!(
                got,
                Err(SkippedFrame::Extended(id & EFF_MASK)),
                "invariant `an extended frame is rejected`: can_id 0x{id:08X}"
            );
        } else {
            let n = usize::from(len.min(8));
            let f = match got {
                Ok(f) => f,
                Err(e) => panic!(
                    "invariant `an 11-bit data frame is accepted`: can_id 0x{id:08X} len {len}: {e}"
                ),
            };
            assert_eq!(
                (u32::from(f.id()), usize::from(f.len()), f.data()),
                (id & SFF_MASK, n, &payload[..n]),
                "invariant `identifier, length and data are kept`: can_id 0x{id:08X} len {len}"
            );
            let again = StandardId::new(f.id())
                .and_then(|sid| <socketcan::CanFrame as EmbeddedFrame>::new(sid, f.data()));
            match again {
                Some(g) => assert_eq!(
                    frame_from_socketcan(&g).as_ref(),
                    Ok(&f),
                    "invariant `sent and received again, the same frame`"
                ),
                None => panic!("invariant `an accepted frame can be sent`: {f:?}"),
            }
        }
    }
}
