//! The Unix-domain-socket baseline's framing: the same fixed-size payloads as the iceoryx2
//! topics ([`EncoderSample`], [`MotorCommand`]), copied as their in-memory bytes.

use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use polyknee_common::msg::{EncoderSample, MotorCommand};

/// A payload sent as its bytes: `#[repr(C)]`, only `u64`/`u32`/`f64` fields, no padding.
///
/// # Safety
/// Implement only for types whose every byte is part of a field and for which every bit
/// pattern is a valid value.
pub(crate) unsafe trait Pod: Copy + Default {}

// SAFETY: both are `#[repr(C)]` of u64/u32/f64 fields; the sizes below prove there is no padding
// (Header 3×8, then 2×4 + 3×8 = 56; Header + 8 + 4 + 4 = 40); any bits are valid u64/u32/f64.
unsafe impl Pod for EncoderSample {}
// SAFETY: see above.
unsafe impl Pod for MotorCommand {}
const _: () = assert!(std::mem::size_of::<EncoderSample>() == 56);
const _: () = assert!(std::mem::size_of::<MotorCommand>() == 40);

/// Size of the largest frame, bytes.
const MAX_FRAME: usize = 64;

/// Writes `v` as one frame.
pub(crate) fn send<T: Pod>(mut s: &UnixStream, v: &T) -> std::io::Result<()> {
    // SAFETY: `T: Pod` has no padding, so all `size_of::<T>()` bytes are initialised.
    let bytes = unsafe {
        std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>())
    };
    s.write_all(bytes)
}

fn decode<T: Pod>(bytes: &[u8]) -> T {
    let mut v = T::default();
    let n = std::mem::size_of::<T>().min(bytes.len());
    // SAFETY: `T: Pod` accepts any bit pattern; at most size_of::<T>() bytes are written.
    unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), (&mut v as *mut T).cast::<u8>(), n) };
    v
}

/// Sets how long [`recv_blocking`] may block (once, not per read: a `setsockopt` per frame
/// would bias the baseline).
pub(crate) fn set_timeout(s: &UnixStream, timeout: Duration) -> std::io::Result<()> {
    s.set_read_timeout(Some(timeout.max(Duration::from_micros(1))))
}

/// Reads one frame, blocking up to the stream's read timeout ([`set_timeout`]); `Ok(None)` on
/// timeout or when the peer closed.
pub(crate) fn recv_blocking<T: Pod>(mut s: &UnixStream) -> std::io::Result<Option<T>> {
    let mut buf = [0u8; MAX_FRAME];
    let n = std::mem::size_of::<T>();
    match s.read_exact(&mut buf[..n]) {
        Ok(()) => Ok(Some(decode(&buf[..n]))),
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::UnexpectedEof
            ) =>
        {
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

/// Frames from a non-blocking stream, assembled from partial reads.
pub(crate) struct FrameReader {
    buf: [u8; MAX_FRAME],
    have: usize,
    /// The peer closed the stream.
    pub closed: bool,
}

impl FrameReader {
    /// An empty reader; puts `s` in non-blocking mode.
    pub(crate) fn new(s: &UnixStream) -> std::io::Result<Self> {
        s.set_nonblocking(true)?;
        Ok(Self {
            buf: [0; MAX_FRAME],
            have: 0,
            closed: false,
        })
    }

    /// The next whole frame, if one is there (never blocks).
    pub(crate) fn try_recv<T: Pod>(&mut self, mut s: &UnixStream) -> std::io::Result<Option<T>> {
        let n = std::mem::size_of::<T>();
        while self.have < n {
            match s.read(&mut self.buf[self.have..n]) {
                Ok(0) => {
                    self.closed = true;
                    return Ok(None);
                }
                Ok(k) => self.have += k,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        self.have = 0;
        Ok(Some(decode(&self.buf[..n])))
    }
}

/// Blocks until `s` is readable or `timeout` passes (poll(2)); true when readable.
pub(crate) fn wait_readable(s: &UnixStream, timeout: Duration) -> bool {
    let mut fd = libc::pollfd {
        fd: s.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as libc::c_int;
    // SAFETY: one valid pollfd.
    unsafe { libc::poll(&mut fd, 1, ms) > 0 }
}

/// Connects to `path`, retrying while the listener is not there yet (up to `patience`).
pub(crate) fn connect(
    path: &std::path::Path,
    patience: Duration,
) -> Result<UnixStream, super::PerfError> {
    let t0 = std::time::Instant::now();
    loop {
        match UnixStream::connect(path) {
            Ok(s) => return Ok(s),
            Err(source) if t0.elapsed() > patience => {
                return Err(super::PerfError::Io {
                    what: format!("connect {}", path.display()),
                    source,
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_whole_and_in_pieces() {
        let (mut a, b) = UnixStream::pair().unwrap();
        let mut s = EncoderSample::default();
        s.header.tick = 7;
        s.header.stamp_ns = u64::MAX - 3;
        s.knee_deg = -12.5;
        send(&a, &s).unwrap();
        set_timeout(&b, Duration::from_secs(1)).unwrap();
        let got: EncoderSample = recv_blocking(&b).unwrap().unwrap();
        assert_eq!(got, s);
        // a frame that arrives in two parts is assembled
        let mut r = FrameReader::new(&b).unwrap();
        let c = MotorCommand::run(9, 1234.5);
        // SAFETY: MotorCommand is Pod (see above).
        let bytes: [u8; 40] = unsafe { std::mem::transmute(c) };
        a.write_all(&bytes[..13]).unwrap();
        assert_eq!(r.try_recv::<MotorCommand>(&b).unwrap(), None);
        a.write_all(&bytes[13..]).unwrap();
        assert!(wait_readable(&b, Duration::from_secs(1)));
        assert_eq!(r.try_recv::<MotorCommand>(&b).unwrap(), Some(c));
        drop(a);
        assert_eq!(r.try_recv::<MotorCommand>(&b).unwrap(), None);
        assert!(r.closed);
    }
}
