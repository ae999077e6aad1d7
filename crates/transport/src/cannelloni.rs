//! [`UdpCannelloni`]: a CAN link over UDP in the cannelloni v2 wire format
//! (`polyknee_canopen::cannelloni` is the codec), so the real `cannelloni` daemon can bridge our
//! processes to a SocketCAN bus: `cannelloni -I can0 -R 127.0.0.1 -r <bind port> -l <peer port>`.
//! One non-blocking `std::net::UdpSocket`, one frame per datagram (lowest latency).

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use polyknee_canopen::cannelloni::{CannelloniConfig, HEADER_LEN, MAX_DATAGRAM, decode, encode};
use polyknee_canopen::frame::CanFrame;
use polyknee_canopen::transport::{CanError, CanTransport};

/// Counters of a [`UdpCannelloni`] link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CannelloniStats {
    /// Datagrams sent.
    pub sent: u64,
    /// Datagrams received from the peer and decoded.
    pub received: u64,
    /// Datagrams that failed to decode.
    pub malformed: u64,
    /// Datagrams from another address.
    pub foreign: u64,
    /// Frames skipped (extended, remote, error, FD).
    pub skipped_frames: u64,
}

/// A CAN link over UDP in the cannelloni v2 format, non-blocking.
#[derive(Debug)]
pub struct UdpCannelloni {
    socket: UdpSocket,
    peer: SocketAddr,
    seq: u8,
    rx: VecDeque<CanFrame>,
    buf: Vec<u8>,
    stats: CannelloniStats,
}

impl UdpCannelloni {
    /// Binds `cfg.bind_addr` (non-blocking) and sends to `cfg.peer_addr`.
    pub fn open(cfg: &CannelloniConfig) -> Result<Self, CanError> {
        let bad = |what: &str, v: &str| {
            CanError::Unavailable(format!(
                "cannelloni: {what} {v:?} is not an address ip:port"
            ))
        };
        let bind: SocketAddr = cfg
            .bind_addr
            .parse()
            .map_err(|_| bad("bind_addr", &cfg.bind_addr))?;
        let peer: SocketAddr = cfg
            .peer_addr
            .parse()
            .map_err(|_| bad("peer_addr", &cfg.peer_addr))?;
        let socket = UdpSocket::bind(bind).map_err(|e| {
            CanError::Unavailable(format!(
                "cannelloni: cannot bind UDP {bind}: {e}; is another process using the port?"
            ))
        })?;
        socket.set_nonblocking(true).map_err(|e| CanError::Io {
            context: format!("cannelloni: set_nonblocking on {bind}"),
            message: e.to_string(),
        })?;
        Ok(Self {
            socket,
            peer,
            seq: 0,
            rx: VecDeque::new(),
            buf: vec![0u8; MAX_DATAGRAM],
            stats: CannelloniStats::default(),
        })
    }

    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, CanError> {
        self.socket.local_addr().map_err(|e| CanError::Io {
            context: "cannelloni: local_addr".to_string(),
            message: e.to_string(),
        })
    }

    /// Blocks until a datagram is pending or `timeout` passed; true if one is (a frame may
    /// still be absent if the datagram is foreign or malformed). For shells that wait on the
    /// bus; the sans-IO cores never call it. I/O errors read as true (let `recv` report them).
    pub fn wait_readable(&self, timeout: Duration) -> bool {
        use rustix::event::{PollFd, PollFlags, Timespec, poll};
        if !self.rx.is_empty() {
            return true;
        }
        let mut fds = [PollFd::new(&self.socket, PollFlags::IN)];
        // ppoll(2) with a nanosecond timeout (rustix's raw Linux syscalls: no libc here, and
        // no rounding up to the kernel's jiffies as a socket read timeout would have)
        let ts = Timespec {
            tv_sec: timeout.as_secs().min(i32::MAX as u64) as _,
            tv_nsec: timeout.subsec_nanos() as _,
        };
        !matches!(poll(&mut fds, Some(&ts)), Ok(0))
    }

    /// Changes the peer (e.g. after binding both ends to port 0 in a test).
    pub fn set_peer(&mut self, peer: SocketAddr) {
        self.peer = peer;
    }

    /// Counters so far.
    pub fn stats(&self) -> CannelloniStats {
        self.stats
    }
}

impl CanTransport for UdpCannelloni {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let mut out = Vec::with_capacity(HEADER_LEN + 13);
        encode(self.seq, std::slice::from_ref(frame), &mut out);
        self.seq = self.seq.wrapping_add(1);
        match self.socket.send_to(&out, self.peer) {
            Ok(_) => {
                self.stats.sent += 1;
                Ok(())
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                Err(CanError::Congested(format!("cannelloni to {}", self.peer)))
            }
            Err(e) => Err(CanError::Io {
                context: format!("cannelloni send to {}", self.peer),
                message: e.to_string(),
            }),
        }
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        loop {
            if let Some(f) = self.rx.pop_front() {
                return Ok(Some(f));
            }
            let (n, from) = match self.socket.recv_from(&mut self.buf) {
                Ok(x) => x,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                // an ICMP port-unreachable from an earlier send: the peer is not up yet
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => return Ok(None),
                Err(e) => {
                    return Err(CanError::Io {
                        context: format!("cannelloni recv for peer {}", self.peer),
                        message: e.to_string(),
                    });
                }
            };
            if from != self.peer {
                self.stats.foreign += 1;
                continue;
            }
            match decode(&self.buf[..n]) {
                Ok(d) => {
                    self.stats.received += 1;
                    self.stats.skipped_frames += u64::from(d.skipped);
                    self.rx.extend(d.frames);
                }
                Err(_) => self.stats.malformed += 1,
            }
        }
    }
}

#[cfg(test)]
#[path = "cannelloni_tests.rs"]
mod tests;
