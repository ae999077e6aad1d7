//! The virtual link against a responder thread that uses the device side of
//! `polyknee_common::amt203::link` (the same `serve` plant-sim's server calls). Ports are
//! ephemeral (127.0.0.1:0), never fixed.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use polyknee_common::amt203::link::{self, Reply, Request};

use super::*;

/// A test responder: `answer` maps each request to the datagrams sent back.
struct Responder {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Responder {
    fn spawn(mut answer: impl FnMut(&[u8]) -> Vec<Vec<u8>> + Send + 'static) -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(10)))
            .unwrap();
        let addr = socket.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 64];
            while !flag.load(Ordering::Relaxed) {
                if let Ok((n, from)) = socket.recv_from(&mut buf) {
                    for d in answer(&buf[..n]) {
                        let _ = socket.send_to(&d, from);
                    }
                }
            }
        });
        Self {
            addr,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Responder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn virtual_enc(addr: SocketAddr, timeout_ms: u32) -> Amt203<VirtualSpi, NoDelay> {
    let cfg = Amt203Config {
        virtual_addr: addr.to_string(),
        timeout_ms,
        ..Amt203Config::default()
    };
    Amt203::new(VirtualSpi::from_config(&cfg).unwrap(), NoDelay, &cfg)
}

#[test]
fn virtual_link_reads_the_simulated_angle() {
    let device = Arc::new(Mutex::new(Amt203Device::default()));
    let dev = device.clone();
    let responder = Responder::spawn(move |d| {
        let mut dev = dev.lock().unwrap();
        link::serve(&mut dev, d)
            .into_iter()
            .map(|r| r.to_vec())
            .collect()
    });
    let mut enc = virtual_enc(responder.addr, 500);
    for deg in [0.0, 12.5, 97.3, 181.0, 359.95] {
        device.lock().unwrap().set_angle_deg(deg);
        assert_eq!(
            enc.read_position(),
            Ok(Counts::from_deg(deg).unwrap()),
            "{deg} deg"
        );
    }
    let stats = enc.spi().stats();
    assert_eq!(stats.timeouts, 0);
    assert_eq!(stats.exchanges, device.lock().unwrap().stats().exchanges);
}

#[test]
fn garbage_and_late_replies_are_discarded() {
    // before each real reply: garbage, a request echoed back, and a reply to an older byte
    let responder = Responder::spawn(|d| {
        let Ok(req) = Request::decode(d) else {
            return vec![];
        };
        vec![
            b"\xff\x00garbage".to_vec(),
            d.to_vec(),
            req.reply(0x10)
                .encode()
                .to_vec()
                .into_iter()
                .take(8)
                .collect(),
            Reply {
                seq: req.seq.wrapping_sub(1),
                miso: RD_POS,
            }
            .encode()
            .to_vec(),
            req.reply(WAIT).encode().to_vec(),
        ]
    });
    let mut spi = VirtualSpi::connect(responder.addr, 500).unwrap();
    assert_eq!(spi.exchange(NOP), Ok(WAIT));
    assert_eq!(spi.exchange(RD_POS), Ok(WAIT));
    assert_eq!(spi.stats().discarded, 8);
    assert_eq!(spi.stats().exchanges, 2);
}

#[test]
fn a_silent_peer_is_a_bus_error_and_not_retried() {
    let responder = Responder::spawn(|_| vec![]);
    let mut enc = virtual_enc(responder.addr, 5);
    let e = enc.read_position().unwrap_err();
    assert_eq!(
        e,
        Amt203Error::Bus(VirtualSpiError::Timeout {
            peer: responder.addr,
            timeout_ms: 5
        })
    );
    assert!(
        e.to_string().contains("is polyknee-plant-sim running"),
        "{e}"
    );
    assert_eq!(enc.spi().stats().timeouts, 1); // the first byte; bus errors are not retried
    assert_eq!(enc.stats().retries, 0);
}

#[test]
fn no_listener_is_a_bus_error() {
    let addr = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap(); // now closed
    let mut spi = VirtualSpi::connect(addr, 20).unwrap();
    // Linux reports the ICMP port-unreachable as ECONNREFUSED on the next call; else a timeout
    let r1 = spi.exchange(NOP);
    let r2 = spi.exchange(NOP);
    for r in [r1, r2] {
        assert!(
            matches!(
                r,
                Err(VirtualSpiError::Refused { .. } | VirtualSpiError::Timeout { .. })
            ),
            "{r:?}"
        );
    }
}

#[test]
fn a_bad_address_names_the_key() {
    let cfg = Amt203Config {
        virtual_addr: "plant-sim:47203".into(),
        ..Amt203Config::default()
    };
    let e = VirtualSpi::from_config(&cfg).unwrap_err();
    assert!(e.to_string().contains("`virtual_addr`"), "{e}");
}
