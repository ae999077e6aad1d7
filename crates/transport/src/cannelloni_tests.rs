//! The UDP cannelloni link: the shared conformance suite on loopback, readiness, and what it
//! drops (foreign and malformed datagrams).

use super::*;
use polyknee_canopen::conformance;

fn f(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).unwrap()
}

fn recv_n(t: &mut impl CanTransport, n: usize) -> Vec<CanFrame> {
    conformance::recv_n(t, n, "test").unwrap()
}

fn udp_pair() -> (UdpCannelloni, UdpCannelloni) {
    let cfg = |b: &str| CannelloniConfig {
        bind_addr: b.into(),
        peer_addr: "127.0.0.1:9".into(),
    };
    let mut a = UdpCannelloni::open(&cfg("127.0.0.1:0")).unwrap();
    let mut b = UdpCannelloni::open(&cfg("127.0.0.1:0")).unwrap();
    a.set_peer(b.local_addr().unwrap());
    b.set_peer(a.local_addr().unwrap());
    (a, b)
}

#[test]
fn udp_cannelloni_conforms_on_loopback() {
    let (mut a, mut b) = udp_pair();
    if let Err(e) = conformance::check_pair(&mut a, &mut b) {
        panic!("conformance: {e}");
    }
    assert_eq!(a.stats().sent, 3);
    assert_eq!(b.stats().received, 3);
}

#[test]
fn udp_cannelloni_wait_readable_sees_a_pending_datagram() {
    let (mut a, b) = udp_pair();
    assert!(!b.wait_readable(std::time::Duration::from_millis(1)));
    a.send(&f(0x080, &[])).unwrap();
    assert!(b.wait_readable(std::time::Duration::from_millis(500)));
}

#[test]
fn udp_cannelloni_drops_foreign_and_malformed_datagrams() {
    let (mut a, mut b) = udp_pair();
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut dgram = Vec::new();
    encode(0, &[f(0x201, &[1, 2])], &mut dgram);
    stranger.send_to(&dgram, b.local_addr().unwrap()).unwrap();
    let a_sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    b.set_peer(a_sock.local_addr().unwrap());
    a_sock
        .send_to(&[2, 0, 0, 0, 1, 0xFF], b.local_addr().unwrap())
        .unwrap(); // truncated
    a_sock.send_to(&dgram, b.local_addr().unwrap()).unwrap();
    assert_eq!(recv_n(&mut b, 1), [f(0x201, &[1, 2])]);
    assert_eq!((b.stats().foreign, b.stats().malformed), (1, 1));
    let _ = a.recv();
}

#[test]
fn an_address_that_is_not_ip_port_is_refused_naming_the_key() {
    let bad = CannelloniConfig {
        bind_addr: "localhost".into(),
        ..CannelloniConfig::default()
    };
    let e = UdpCannelloni::open(&bad).unwrap_err();
    assert!(e.to_string().contains("bind_addr"), "{e}");
}
