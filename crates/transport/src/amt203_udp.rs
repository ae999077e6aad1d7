//! [`VirtualSpi`]: a `SpiDevice` whose peer is the simulated AMT203 in plant-sim, over UDP.
//! One request datagram per byte and one reply ([`polyknee_amt203::link`]).

use std::fmt;
use std::io;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use embedded_hal::spi::{self, ErrorType, Operation, SpiDevice};
use polyknee_amt203::Amt203Config;
use polyknee_amt203::link::{Reply, Request};

/// Counters of the virtual link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Bytes exchanged successfully.
    pub exchanges: u64,
    /// Bytes with no reply in time.
    pub timeouts: u64,
    /// Datagrams discarded: garbage, or late replies to earlier bytes.
    pub discarded: u64,
}

/// Why the virtual link failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum VirtualSpiError {
    /// `virtual_addr` is not an `ip:port`.
    Addr {
        /// As configured.
        addr: String,
    },
    /// The local socket could not be created.
    Socket {
        /// The OS error.
        message: String,
    },
    /// No reply within the timeout.
    Timeout {
        /// The simulated encoder's address.
        peer: SocketAddr,
        /// The timeout, ms.
        timeout_ms: u32,
    },
    /// Nothing listens at the address (ICMP port unreachable).
    Refused {
        /// The simulated encoder's address.
        peer: SocketAddr,
    },
    /// Sending or receiving failed otherwise.
    Io {
        /// The simulated encoder's address.
        peer: SocketAddr,
        /// The OS error.
        message: String,
    },
    /// The transaction held chip select low for more than one byte.
    MultiByte {
        /// Bytes in the transaction.
        bytes: usize,
    },
}

impl fmt::Display for VirtualSpiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Addr { addr } => write!(
                f,
                "virtual AMT203 address {addr:?} is not an ip:port; set `virtual_addr` to e.g. \
                 127.0.0.1:47203"
            ),
            Self::Socket { message } => {
                write!(
                    f,
                    "cannot open a UDP socket for the virtual AMT203 link: {message}"
                )
            }
            Self::Timeout { peer, timeout_ms } => write!(
                f,
                "no reply from the simulated AMT203 at {peer} within {timeout_ms} ms: is \
                 polyknee-plant-sim running with its AMT203 server on that address? (raise \
                 `timeout_ms` on a loaded machine)"
            ),
            Self::Refused { peer } => write!(
                f,
                "nothing listens at {peer} for the simulated AMT203: start polyknee-plant-sim \
                 with its AMT203 server, or check `virtual_addr`"
            ),
            Self::Io { peer, message } => {
                write!(f, "virtual AMT203 link to {peer} failed: {message}")
            }
            Self::MultiByte { bytes } => write!(
                f,
                "virtual AMT203: one transaction carried {bytes} bytes; the AMT203 needs chip \
                 select released after every byte (one transaction per byte)"
            ),
        }
    }
}

impl std::error::Error for VirtualSpiError {}

impl spi::Error for VirtualSpiError {
    fn kind(&self) -> spi::ErrorKind {
        spi::ErrorKind::Other
    }
}

/// The encoder side of the virtual link. Each byte is one datagram to `peer` and waits up to
/// the timeout for the reply with the same sequence number; other datagrams (garbage, late
/// replies) are discarded and counted. The socket is connected, so only `peer` is heard.
#[derive(Debug)]
pub struct VirtualSpi {
    socket: UdpSocket,
    peer: SocketAddr,
    timeout: Duration,
    timeout_ms: u32,
    seq: u32,
    stats: LinkStats,
}

impl VirtualSpi {
    /// A link to the simulated AMT203 at `peer`, waiting `timeout_ms` (at least 1) per byte.
    /// Binds an ephemeral local port (on loopback when `peer` is loopback).
    pub fn connect(peer: SocketAddr, timeout_ms: u32) -> Result<Self, VirtualSpiError> {
        let local_ip = match peer.ip() {
            ip if ip.is_loopback() => ip,
            IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        let sock_err = |e: io::Error| VirtualSpiError::Socket {
            message: e.to_string(),
        };
        let socket = UdpSocket::bind((local_ip, 0)).map_err(sock_err)?;
        socket.connect(peer).map_err(sock_err)?;
        let timeout_ms = timeout_ms.max(1);
        Ok(Self {
            socket,
            peer,
            timeout: Duration::from_millis(timeout_ms.into()),
            timeout_ms,
            seq: 0,
            stats: LinkStats::default(),
        })
    }

    /// A link to `cfg.virtual_addr` with `cfg.timeout_ms`.
    pub fn from_config(cfg: &Amt203Config) -> Result<Self, VirtualSpiError> {
        let peer = cfg
            .virtual_addr
            .parse()
            .map_err(|_| VirtualSpiError::Addr {
                addr: cfg.virtual_addr.clone(),
            })?;
        Self::connect(peer, cfg.timeout_ms)
    }

    /// The simulated encoder's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// Counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// One byte across the link.
    pub fn exchange(&mut self, mosi: u8) -> Result<u8, VirtualSpiError> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        let peer = self.peer;
        let io_err = |e: io::Error| match e.kind() {
            io::ErrorKind::ConnectionRefused => VirtualSpiError::Refused { peer },
            _ => VirtualSpiError::Io {
                peer,
                message: e.to_string(),
            },
        };
        self.socket
            .send(&Request { seq, mosi }.encode())
            .map_err(io_err)?;
        let deadline = Instant::now() + self.timeout;
        let mut buf = [0u8; 64];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.stats.timeouts += 1;
                return Err(VirtualSpiError::Timeout {
                    peer,
                    timeout_ms: self.timeout_ms,
                });
            }
            self.socket.set_read_timeout(Some(left)).map_err(io_err)?;
            match self.socket.recv(&mut buf) {
                Ok(n) => match Reply::decode(&buf[..n]) {
                    Ok(r) if r.seq == seq => {
                        self.stats.exchanges += 1;
                        return Ok(r.miso);
                    }
                    _ => self.stats.discarded += 1,
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(io_err(e)),
            }
        }
    }
}

impl ErrorType for VirtualSpi {
    type Error = VirtualSpiError;
}

impl SpiDevice for VirtualSpi {
    fn transaction(&mut self, operations: &mut [Operation<'_, u8>]) -> Result<(), Self::Error> {
        crate::spi_one_byte::transaction(
            operations,
            |bytes| VirtualSpiError::MultiByte { bytes },
            |b| self.exchange(b),
        )
    }
}
