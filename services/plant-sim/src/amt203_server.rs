//! The simulated AMT203-V on UDP: answers the encoder service's virtual link
//! (`polyknee_encoder::amt203::VirtualSpi`) byte by byte from a shared [`Amt203Device`], whose
//! true angle the plant sets each period. The bytes and their timing (wait bytes, echo, FIFO)
//! are the device model's; this thread only moves datagrams ([`link::serve`]).
//!
//! One request datagram in, one reply out, to the sender. Datagrams that are not link requests
//! are counted and ignored. The thread polls a stop flag every [`Amt203Server::POLL_MS`] ms;
//! [`Amt203Server::stop`] (or drop) joins it.

use std::fmt;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use polyknee_common::amt203::link;
use polyknee_common::amt203::{Amt203Config, Amt203Device};

/// Counters of the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServerStats {
    /// Requests answered (bytes exchanged with the device).
    pub served: u64,
    /// Datagrams ignored because they were not link requests.
    pub garbage: u64,
    /// Socket errors other than the poll timeout (the loop carries on).
    pub socket_errors: u64,
}

#[derive(Debug, Default)]
struct Counters {
    served: AtomicU64,
    garbage: AtomicU64,
    socket_errors: AtomicU64,
}

/// Why the server could not start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Amt203ServerError {
    /// The configured address is not an `ip:port`.
    Addr {
        /// As configured.
        addr: String,
    },
    /// The UDP socket could not be bound or set up.
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        message: String,
    },
    /// The server thread could not be started.
    Spawn {
        /// The OS error.
        message: String,
    },
}

impl fmt::Display for Amt203ServerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Addr { addr } => write!(
                f,
                "simulated AMT203 address {addr:?} is not an ip:port; set `virtual_addr` to e.g. \
                 127.0.0.1:47203"
            ),
            Self::Bind { addr, message } => write!(
                f,
                "cannot serve the simulated AMT203 on {addr}: {message}; is another plant-sim \
                 running? pick a free port in `virtual_addr`"
            ),
            Self::Spawn { message } => {
                write!(f, "cannot start the simulated AMT203 thread: {message}")
            }
        }
    }
}

impl std::error::Error for Amt203ServerError {}

/// A running simulated-AMT203 server.
#[derive(Debug)]
pub struct Amt203Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    counters: Arc<Counters>,
    thread: Option<JoinHandle<()>>,
}

impl Amt203Server {
    /// Poll period of the stop flag (the socket's read timeout), ms.
    pub const POLL_MS: u64 = 20;

    /// Binds `addr` (port 0 picks a free port; see [`Self::local_addr`]) and answers requests
    /// with `device` on a thread named `amt203-server`.
    pub fn spawn(
        addr: SocketAddr,
        device: Arc<Mutex<Amt203Device>>,
    ) -> Result<Self, Amt203ServerError> {
        let bind_err = |e: io::Error| Amt203ServerError::Bind {
            addr,
            message: e.to_string(),
        };
        let socket = UdpSocket::bind(addr).map_err(bind_err)?;
        socket
            .set_read_timeout(Some(Duration::from_millis(Self::POLL_MS)))
            .map_err(bind_err)?;
        let local = socket.local_addr().map_err(bind_err)?;
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(Counters::default());
        let thread = std::thread::Builder::new()
            .name("amt203-server".into())
            .spawn({
                let (stop, counters) = (stop.clone(), counters.clone());
                move || serve(&socket, &device, &stop, &counters)
            })
            .map_err(|e| Amt203ServerError::Spawn {
                message: e.to_string(),
            })?;
        tracing::info!("plant-sim: simulated AMT203 listening on udp {local}");
        Ok(Self {
            addr: local,
            stop,
            counters,
            thread: Some(thread),
        })
    }

    /// Serves on `cfg.virtual_addr`, the address the encoder's virtual link sends to.
    pub fn spawn_from_config(
        cfg: &Amt203Config,
        device: Arc<Mutex<Amt203Device>>,
    ) -> Result<Self, Amt203ServerError> {
        let addr = cfg
            .virtual_addr
            .parse()
            .map_err(|_| Amt203ServerError::Addr {
                addr: cfg.virtual_addr.clone(),
            })?;
        Self::spawn(addr, device)
    }

    /// The bound address (with the real port when spawned on port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Counters so far.
    pub fn stats(&self) -> ServerStats {
        ServerStats {
            served: self.counters.served.load(Ordering::Relaxed),
            garbage: self.counters.garbage.load(Ordering::Relaxed),
            socket_errors: self.counters.socket_errors.load(Ordering::Relaxed),
        }
    }

    /// Stops the thread and waits for it (at most about [`Self::POLL_MS`]); returns the final
    /// counters.
    pub fn stop(mut self) -> ServerStats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::warn!("plant-sim: the simulated AMT203 thread panicked");
        }
    }
}

impl Drop for Amt203Server {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn serve(socket: &UdpSocket, device: &Mutex<Amt203Device>, stop: &AtomicBool, c: &Counters) {
    // larger than any link datagram: an oversized one arrives truncated and fails on length
    let mut buf = [0u8; 64];
    while !stop.load(Ordering::Relaxed) {
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                let reply = {
                    let mut dev = device.lock().unwrap_or_else(PoisonError::into_inner);
                    link::serve(&mut dev, &buf[..n])
                };
                match reply {
                    Ok(d) => {
                        c.served.fetch_add(1, Ordering::Relaxed);
                        if socket.send_to(&d, from).is_err() {
                            c.socket_errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Err(e) => {
                        if c.garbage.fetch_add(1, Ordering::Relaxed) == 0 {
                            tracing::warn!("plant-sim: ignoring a datagram from {from}: {e}");
                        }
                    }
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(_) => {
                // e.g. a reported ICMP error; do not spin on a persistent one
                c.socket_errors.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use polyknee_common::amt203::link::{Reply, Request};
    use polyknee_common::amt203::{Counts, Next, PositionRead, WAIT};

    use super::*;

    fn client(server: &Amt203Server) -> UdpSocket {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        s.connect(server.local_addr()).unwrap();
        s
    }

    fn exchange(s: &UdpSocket, seq: u32, mosi: u8) -> Reply {
        s.send(&Request { seq, mosi }.encode()).unwrap();
        let mut buf = [0u8; 64];
        let n = s.recv(&mut buf).unwrap();
        Reply::decode(&buf[..n]).unwrap()
    }

    fn spawn_local(device: &Arc<Mutex<Amt203Device>>) -> Amt203Server {
        Amt203Server::spawn("127.0.0.1:0".parse().unwrap(), device.clone()).unwrap()
    }

    #[test]
    fn answers_a_position_read_byte_by_byte() {
        let device = Arc::new(Mutex::new(Amt203Device::default()));
        device.lock().unwrap().set_angle_deg(123.4);
        let server = spawn_local(&device);
        assert_ne!(server.local_addr().port(), 0);
        let s = client(&server);
        let mut read = PositionRead::new(20);
        let mut mosi = read.start();
        let mut seq = 0;
        let counts = loop {
            seq += 1;
            let reply = exchange(&s, seq, mosi);
            assert_eq!(reply.seq, seq);
            match read.on_miso(reply.miso).unwrap() {
                Next::Send(b) => mosi = b,
                Next::Done(c) => break c,
            }
        };
        assert_eq!(counts, Counts::from_deg(123.4).unwrap());
        let stats = server.stop();
        assert_eq!(stats.served, u64::from(seq));
        assert_eq!(stats.garbage, 0);
        assert_eq!(device.lock().unwrap().stats().exchanges, u64::from(seq));
    }

    #[test]
    fn garbage_is_counted_and_ignored() {
        let device = Arc::new(Mutex::new(Amt203Device::default()));
        let server = spawn_local(&device);
        let s = client(&server);
        s.send(b"").unwrap();
        s.send(&[0xAB; 200]).unwrap();
        s.send(&Reply { seq: 1, miso: 0 }.encode()).unwrap(); // a reply is not a request
        // still serving, in order: the next request is answered
        assert_eq!(exchange(&s, 9, 0x00), Reply { seq: 9, miso: WAIT });
        let stats = server.stop();
        assert_eq!(stats.garbage, 3);
        assert_eq!(stats.served, 1);
        assert_eq!(device.lock().unwrap().stats().exchanges, 1);
    }

    #[test]
    fn a_busy_port_is_a_clear_error() {
        let device = Arc::new(Mutex::new(Amt203Device::default()));
        let first = spawn_local(&device);
        let e = Amt203Server::spawn(first.local_addr(), device.clone()).unwrap_err();
        assert!(e.to_string().contains("pick a free port"), "{e}");
        let cfg = Amt203Config {
            virtual_addr: "nowhere".into(),
            ..Amt203Config::default()
        };
        assert_eq!(
            Amt203Server::spawn_from_config(&cfg, device).unwrap_err(),
            Amt203ServerError::Addr {
                addr: "nowhere".into()
            }
        );
    }

    #[test]
    fn a_poisoned_device_lock_does_not_stop_the_server() {
        let device = Arc::new(Mutex::new(Amt203Device::default()));
        let d = device.clone();
        let _ = std::thread::spawn(move || {
            let _guard = d.lock().unwrap();
            panic!("poison the lock");
        })
        .join();
        assert!(device.is_poisoned());
        let server = spawn_local(&device);
        let s = client(&server);
        assert_eq!(exchange(&s, 1, 0x00).miso, WAIT);
    }
}
