//! The real CAN bus through the Linux kernel's SocketCAN (socketcan 4 crate), as a
//! [`CanTransport`]. Built on Linux with the cargo feature `socketcan` (default); elsewhere,
//! or without the feature, [`SocketCanTransport::open`] returns an error that says so.
//!
//! On the onboard computer (docs/HARDWARE.md):
//! ```text
//! ip link set can0 type can bitrate 1000000 restart-ms 100
//! ip link set can0 txqueuelen 1000
//! ip link set can0 up
//! ```
//! A full transmit queue (ENOBUFS: nobody acknowledges, bus unpowered or congested) is
//! [`CanError::Congested`]; a bus-off error frame is [`CanError::BusOff`], whether `recv` or
//! `wait_readable` reads it (the latter hands it to the next `recv`). Other error frames
//! are counted and skipped. Extended and remote frames are skipped (the CANopen subset uses
//! 11-bit data frames): [`frame_from_socketcan`] is the conversion, [`SkippedFrame`] why a
//! frame is skipped.

#[cfg(all(target_os = "linux", feature = "socketcan"))]
pub use imp::{SocketCanTransport, frame_from_socketcan};
#[cfg(not(all(target_os = "linux", feature = "socketcan")))]
pub use unsupported::SocketCanTransport;

#[allow(unused_imports)]
use polyknee_canopen::{CanError, CanFrame, CanTransport};

/// Why a frame read from SocketCAN is not handed to CANopen: the transport skips it and
/// counts it in `skipped()` (a bus-off error frame is reported as [`CanError::BusOff`]
/// instead).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SkippedFrame {
    /// An extended frame: its 29-bit identifier (the CANopen subset uses 11-bit ones).
    #[error("extended frame 0x{0:08X}: the CANopen subset uses 11-bit identifiers")]
    Extended(u32),
    /// A remote (RTR) frame: its identifier (11 or 29 bits).
    #[error("remote (RTR) frame 0x{0:X}")]
    Remote(u32),
    /// An error frame: its error class bits (`can_id` without the flags).
    #[error("error frame, class 0x{0:08X}")]
    Error(u32),
    /// A data frame our [`CanFrame`] cannot hold (the kernel never delivers one).
    #[error("data frame 0x{id:X} is not a CAN frame: {reason}")]
    Malformed {
        /// Its identifier.
        id: u32,
        /// What [`CanFrame::new`] said.
        reason: String,
    },
}

/// The fix the open errors point to.
const SETUP_HINT: &str = "on the onboard computer: `ip link set can0 up type can bitrate 1000000`; in simulation use the cannelloni transport";

#[cfg(all(target_os = "linux", feature = "socketcan"))]
mod imp {
    use std::cell::{Cell, RefCell};
    use std::collections::VecDeque;
    use std::io;
    use std::time::Duration;

    use ::socketcan::{CanSocket, EmbeddedFrame, Id, Socket, SocketOptions};

    use super::{CanError, CanFrame, CanTransport, SETUP_HINT, SkippedFrame};

    /// Linux errno values (identical on x86-64 and ARM).
    const ENODEV: i32 = 19;
    const EAFNOSUPPORT: i32 = 97;
    const ENOBUFS: i32 = 105;

    /// A non-blocking raw CAN socket bound to one interface.
    #[derive(Debug)]
    pub struct SocketCanTransport {
        socket: CanSocket,
        interface: String,
        /// Frames read by `wait_readable`, handed out first by `recv`.
        pending: RefCell<VecDeque<CanFrame>>,
        /// A bus-off read by `wait_readable`, returned by the next `recv`.
        pending_error: RefCell<Option<CanError>>,
        skipped: Cell<u64>,
    }

    impl SocketCanTransport {
        /// Opens `interface` (e.g. `can0`), non-blocking, with error frames enabled. On a
        /// kernel without AF_CAN (as on our development machines) this fails with a message
        /// that says so and how to set up the real bus.
        pub fn open(interface: &str) -> Result<Self, CanError> {
            let socket = CanSocket::open(interface).map_err(|e| open_error(interface, &e))?;
            let io = |what: &str, e: io::Error| CanError::Io {
                context: format!("SocketCAN {interface}: {what}"),
                message: e.to_string(),
            };
            socket
                .set_nonblocking(true)
                .map_err(|e| io("set_nonblocking", e))?;
            socket
                .set_error_filter_accept_all()
                .map_err(|e| io("error filter", e))?;
            Ok(Self {
                socket,
                interface: interface.to_string(),
                pending: RefCell::new(VecDeque::new()),
                pending_error: RefCell::new(None),
                skipped: Cell::new(0),
            })
        }

        /// Blocks until a frame is readable or `timeout` passed; true if one is. For shells
        /// that wait on the bus. A frame read here is returned by the next `recv`; so is a
        /// bus-off error frame, as [`CanError::BusOff`] (true is returned at once).
        pub fn wait_readable(&self, timeout: Duration) -> bool {
            if !self.pending.borrow().is_empty() || self.pending_error.borrow().is_some() {
                return true;
            }
            match self.socket.read_frame_timeout(timeout) {
                Ok(::socketcan::CanFrame::Error(e)) if e.into_error().is_bus_off() => {
                    *self.pending_error.borrow_mut() = Some(self.bus_off());
                    true
                }
                Ok(frame) => {
                    match frame_from_socketcan(&frame) {
                        Ok(f) => self.pending.borrow_mut().push_back(f),
                        Err(_) => self.skipped.set(self.skipped.get() + 1),
                    }
                    true
                }
                Err(e) => !matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                ),
            }
        }

        /// Frames skipped so far (extended, remote, non-bus-off error frames).
        pub fn skipped(&self) -> u64 {
            self.skipped.get()
        }

        fn bus_off(&self) -> CanError {
            CanError::BusOff(format!("SocketCAN {}", self.interface))
        }
    }

    fn open_error(interface: &str, e: &io::Error) -> CanError {
        // `open` resolves the name before creating the socket, so probe AF_CAN separately
        let af_can =
            !matches!(CanSocket::open_iface(0), Err(p) if p.raw_os_error() == Some(EAFNOSUPPORT));
        if !af_can || e.raw_os_error() == Some(EAFNOSUPPORT) {
            CanError::Unavailable(format!(
                "SocketCAN is not available on this kernel (no AF_CAN): opening {interface:?} failed ({e}); {SETUP_HINT}"
            ))
        } else if e.raw_os_error() == Some(ENODEV) {
            CanError::Unavailable(format!(
                "no CAN interface {interface:?} ({e}); {SETUP_HINT} (or `ip link add dev vcan0 type vcan` for a virtual bus)"
            ))
        } else {
            CanError::Unavailable(format!(
                "cannot open CAN interface {interface:?}: {e}; {SETUP_HINT}"
            ))
        }
    }

    fn raw_id(id: Id) -> u32 {
        match id {
            Id::Standard(id) => u32::from(id.as_raw()),
            Id::Extended(id) => id.as_raw(),
        }
    }

    /// A frame read from SocketCAN (as `read_frame` gives it) as one of ours: an 11-bit data
    /// frame keeps its identifier (≤ 0x7FF), its length (0–8 bytes) and its data. An
    /// extended, remote or error frame is a [`SkippedFrame`] (the transport skips and counts
    /// it; it checks error frames for bus-off first). Total: never panics, for any frame the
    /// kernel or a caller builds (fuzz target `socketcan_frame` of `polyknee-fuzzing`).
    pub fn frame_from_socketcan(frame: &::socketcan::CanFrame) -> Result<CanFrame, SkippedFrame> {
        match frame {
            ::socketcan::CanFrame::Data(d) => match d.id() {
                Id::Standard(id) => {
                    CanFrame::new(id.as_raw(), d.data()).map_err(|e| SkippedFrame::Malformed {
                        id: u32::from(id.as_raw()),
                        reason: e.to_string(),
                    })
                }
                Id::Extended(id) => Err(SkippedFrame::Extended(id.as_raw())),
            },
            ::socketcan::CanFrame::Remote(r) => Err(SkippedFrame::Remote(raw_id(r.id()))),
            ::socketcan::CanFrame::Error(e) => Err(SkippedFrame::Error(e.error_bits())),
        }
    }

    impl CanTransport for SocketCanTransport {
        fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
            let id = ::socketcan::StandardId::new(frame.id()).ok_or_else(|| CanError::Io {
                context: format!("SocketCAN {}: send", self.interface),
                message: format!("identifier 0x{:X} is not 11-bit", frame.id()),
            })?;
            let data =
                ::socketcan::CanFrame::new(id, frame.data()).ok_or_else(|| CanError::Io {
                    context: format!("SocketCAN {}: send", self.interface),
                    message: format!("cannot build a frame of {} bytes", frame.len()),
                })?;
            match self.socket.write_frame(&data) {
                Ok(()) => Ok(()),
                Err(e)
                    if e.raw_os_error() == Some(ENOBUFS)
                        || e.kind() == io::ErrorKind::WouldBlock =>
                {
                    Err(CanError::Congested(format!("SocketCAN {}", self.interface)))
                }
                Err(e) => Err(CanError::Io {
                    context: format!("SocketCAN {}: send {frame}", self.interface),
                    message: e.to_string(),
                }),
            }
        }

        fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
            if let Some(f) = self.pending.get_mut().pop_front() {
                return Ok(Some(f));
            }
            if let Some(e) = self.pending_error.get_mut().take() {
                return Err(e);
            }
            loop {
                match self.socket.read_frame() {
                    Ok(::socketcan::CanFrame::Error(e)) if e.into_error().is_bus_off() => {
                        return Err(self.bus_off());
                    }
                    Ok(frame) => match frame_from_socketcan(&frame) {
                        Ok(f) => return Ok(Some(f)),
                        Err(_) => self.skipped.set(self.skipped.get() + 1),
                    },
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                    Err(e) => {
                        return Err(CanError::Io {
                            context: format!("SocketCAN {}: receive", self.interface),
                            message: e.to_string(),
                        });
                    }
                }
            }
        }
    }
}

#[cfg(not(all(target_os = "linux", feature = "socketcan")))]
mod unsupported {
    use std::time::Duration;

    use super::{CanError, CanFrame, CanTransport, SETUP_HINT};

    /// Stand-in when built without SocketCAN support: `open` always fails.
    #[derive(Debug)]
    pub struct SocketCanTransport {
        _never: (),
    }

    impl SocketCanTransport {
        /// Always an error: this build has no SocketCAN (not Linux, or the `socketcan`
        /// feature is off).
        pub fn open(interface: &str) -> Result<Self, CanError> {
            Err(CanError::Unavailable(format!(
                "cannot open CAN interface {interface:?}: this build has no SocketCAN support (Linux with the cargo feature `socketcan` is needed); {SETUP_HINT}"
            )))
        }

        /// Never readable.
        pub fn wait_readable(&self, _timeout: Duration) -> bool {
            false
        }
    }

    impl CanTransport for SocketCanTransport {
        fn send(&mut self, _frame: &CanFrame) -> Result<(), CanError> {
            Err(CanError::Unavailable(
                "SocketCAN is not built in".to_string(),
            ))
        }
        fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
            Err(CanError::Unavailable(
                "SocketCAN is not built in".to_string(),
            ))
        }
    }
}

#[cfg(all(test, target_os = "linux", feature = "socketcan"))]
mod tests {
    use super::*;

    /// On this machine (no AF_CAN) or any machine without `can0`, `open` fails with the setup
    /// hint instead of panicking. Never constructs a bus connection otherwise.
    #[test]
    fn open_without_a_bus_fails_with_the_setup_hint() {
        match SocketCanTransport::open("polyknee-no-such-can9") {
            Err(CanError::Unavailable(msg)) => {
                assert!(
                    msg.contains("ip link set can0 up type can bitrate 1000000"),
                    "{msg}"
                );
                assert!(msg.contains("cannelloni"), "{msg}");
            }
            other => panic!("expected Unavailable, got {other:?}"),
        }
    }

    /// The transport conformance suite of `polyknee-canopen`, run on two sockets of a virtual
    /// CAN interface (`POLYKNEE_TEST_CAN`, default `vcan0`; create it with `ip link add dev
    /// vcan0 type vcan && ip link set vcan0 up`). Where the kernel has no AF_CAN or the
    /// interface is absent, the test says it skipped and passes.
    #[test]
    fn socketcan_passes_the_transport_conformance_suite() {
        let iface = std::env::var("POLYKNEE_TEST_CAN").unwrap_or_else(|_| "vcan0".to_string());
        let (mut a, mut b) = match (
            SocketCanTransport::open(&iface),
            SocketCanTransport::open(&iface),
        ) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => {
                eprintln!("skipped: SocketCAN conformance on {iface:?} needs a CAN interface: {e}");
                return;
            }
        };
        if let Err(e) = polyknee_canopen::conformance::check_pair(&mut a, &mut b) {
            panic!("SocketCAN on {iface:?} breaks the transport contract: {e}");
        }
    }
}
