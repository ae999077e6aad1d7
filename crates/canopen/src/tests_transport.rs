//! Transports: one conformance suite instantiated for every in-process `CanTransport` (memory,
//! FaultyBus without faults; the UDP link's is in polyknee-transport), then each implementation's own behaviour, and the
//! cannelloni v2 codec against hand-built datagrams of `doc/udp_format.md`.

use super::cannelloni::{self, CannelloniConfig, CannelloniError};
use super::frame::CanFrame;
use super::transport::{CanTransport, FaultConfig, FaultyBus, MemoryBus};

fn f(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).unwrap()
}

/// The shared suite; a broken promise fails the test with its step.
fn conformance(a: &mut impl CanTransport, b: &mut impl CanTransport) {
    if let Err(e) = super::conformance::check_pair(a, b) {
        panic!("conformance: {e}");
    }
}

fn recv_n(t: &mut impl CanTransport, n: usize) -> Vec<CanFrame> {
    super::conformance::recv_n(t, n, "test").unwrap()
}

#[test]
fn memory_bus_conforms() {
    let bus = MemoryBus::new();
    conformance(&mut bus.endpoint(), &mut bus.endpoint());
}

#[test]
fn faulty_bus_without_faults_conforms() {
    let bus = MemoryBus::new();
    let cfg = FaultConfig::default();
    conformance(
        &mut FaultyBus::new(bus.endpoint(), &cfg),
        &mut FaultyBus::new(bus.endpoint(), &cfg),
    );
}

#[test]
fn cannelloni_config_validation_names_the_field() {
    assert!(
        CannelloniConfig::default()
            .validate("motor.cannelloni")
            .is_ok()
    );
    let bad = CannelloniConfig {
        bind_addr: "localhost".into(),
        ..CannelloniConfig::default()
    };
    let e = bad.validate("motor.cannelloni").unwrap_err();
    assert_eq!(e.key, "motor.cannelloni.bind_addr");
    let same = CannelloniConfig {
        peer_addr: "127.0.0.1:20000".into(),
        ..CannelloniConfig::default()
    };
    assert_eq!(same.validate("c").unwrap_err().key, "c.peer_addr");
}

#[test]
fn memory_bus_broadcasts_loops_back_on_request_and_drops_when_full() {
    let bus = MemoryBus::with_capacity(2);
    let mut a = bus.endpoint_with_loopback();
    let b = bus.endpoint();
    let mut c = bus.endpoint();
    for i in 0..3u8 {
        a.send(&f(0x100 + u16::from(i), &[i])).unwrap();
    }
    assert_eq!(b.pending(), 2);
    assert_eq!(recv_n(&mut c, 2), [f(0x100, &[0]), f(0x101, &[1])]);
    assert_eq!(recv_n(&mut a, 2).len(), 2); // loopback
    assert_eq!(bus.frames_sent(), 3);
    assert_eq!(bus.frames_dropped(), 3); // the third frame at a, b and c
    drop(b);
    a.send(&f(0x7FF, &[])).unwrap();
    assert_eq!(bus.frames_dropped(), 3); // a detached endpoint gets nothing
}

#[test]
fn faulty_bus_drops_are_seeded_and_near_the_probability() {
    let run = |seed| {
        let bus = MemoryBus::with_capacity(100_000);
        let cfg = FaultConfig {
            seed,
            drop_tx_probability: 0.1,
            ..FaultConfig::default()
        };
        let mut tx = FaultyBus::new(bus.endpoint(), &cfg);
        let mut rx = bus.endpoint();
        for i in 0..10_000u32 {
            tx.send(&f(0x201, &i.to_le_bytes())).unwrap();
        }
        let got: Vec<CanFrame> = std::iter::from_fn(|| rx.recv().unwrap()).collect();
        (tx.stats(), got)
    };
    let (s1, g1) = run(7);
    let (s2, g2) = run(7);
    assert_eq!((s1, &g1), (s2, &g2), "same seed, same losses");
    assert!(
        (900..=1100).contains(&s1.dropped_tx),
        "{} of 10,000 dropped at p = 0.1",
        s1.dropped_tx
    );
    assert_eq!(g1.len() as u64 + s1.dropped_tx, 10_000);
    assert_ne!(run(8).1, g1);
    let bad = FaultConfig {
        drop_rx_probability: 1.5,
        ..FaultConfig::default()
    };
    assert_eq!(
        bad.validate("can.faults").unwrap_err().key,
        "can.faults.drop_rx_probability"
    );
}

#[test]
fn faulty_bus_flips_exactly_one_bit() {
    let bus = MemoryBus::new();
    let mut tx = bus.endpoint();
    let cfg = FaultConfig {
        bit_flip_probability: 1.0,
        ..FaultConfig::default()
    };
    let mut rx = FaultyBus::new(bus.endpoint(), &cfg);
    let orig = f(0x181, &[0x27, 0x02, 0xE8, 0x03, 0, 0]);
    tx.send(&orig).unwrap();
    let got = rx.recv().unwrap().unwrap();
    let diff: u32 = orig
        .data()
        .iter()
        .zip(got.data())
        .map(|(a, b)| (a ^ b).count_ones())
        .sum();
    assert_eq!((diff, got.id(), got.len()), (1, 0x181, 6));
}

#[test]
fn cannelloni_golden_datagram() {
    // version 2, DATA, seq 7, count 2; 601#2F60600009000000 and 080# (big-endian can_id)
    let want: &[u8] = &[
        0x02, 0x00, 0x07, 0x00, 0x02, //
        0x00, 0x00, 0x06, 0x01, 0x08, 0x2F, 0x60, 0x60, 0x00, 0x09, 0x00, 0x00, 0x00, //
        0x00, 0x00, 0x00, 0x80, 0x00,
    ];
    let frames = [
        f(0x601, &[0x2F, 0x60, 0x60, 0x00, 0x09, 0, 0, 0]),
        f(0x080, &[]),
    ];
    let mut out = Vec::new();
    cannelloni::encode(7, &frames, &mut out);
    assert_eq!(out, want);
    let d = cannelloni::decode(want).unwrap();
    assert_eq!((d.seq, d.frames.as_slice(), d.skipped), (7, &frames[..], 0));
}

#[test]
fn cannelloni_skips_extended_remote_and_fd_frames_but_keeps_framing() {
    let dgram: &[u8] = &[
        0x02, 0x00, 0x00, 0x00, 0x04, //
        0x80, 0x00, 0x12, 0x34, 0x02, 0xAA, 0xBB, // EFF, 2 bytes
        0x40, 0x00, 0x06, 0x01, 0x08, // RTR with DLC 8: no data bytes
        0x00, 0x00, 0x01, 0x23, 0x82, 0x01, 0xCC, 0xDD, // FD: len 2 | 0x80, flags
        0x00, 0x00, 0x02, 0x01, 0x01, 0x06, // 201#06
    ];
    let d = cannelloni::decode(dgram).unwrap();
    assert_eq!(
        (d.frames.as_slice(), d.skipped),
        (&[f(0x201, &[0x06])][..], 3)
    );
}

#[test]
fn cannelloni_rejects_garbage_with_a_reason() {
    use CannelloniError as E;
    assert_eq!(cannelloni::decode(&[2, 0, 0]), Err(E::TooShort(3)));
    assert_eq!(cannelloni::decode(&[1, 0, 0, 0, 1]), Err(E::BadVersion(1)));
    assert_eq!(cannelloni::decode(&[2, 1, 0, 0, 1]), Err(E::NotData(1)));
    assert_eq!(cannelloni::decode(&[2, 0, 0, 0, 0]), Err(E::Empty));
    assert_eq!(
        cannelloni::decode(&[2, 0, 0, 0, 2, 0, 0, 0, 0x80, 0]),
        Err(E::Truncated(1))
    );
    assert_eq!(
        cannelloni::decode(&[2, 0, 0, 0, 1, 0, 0, 0, 0x80, 1]),
        Err(E::Truncated(0))
    );
    assert_eq!(
        cannelloni::decode(&[2, 0, 0, 0, 1, 0, 0, 0, 0x80, 9]),
        Err(E::BadLength { index: 0, len: 9 })
    );
    assert_eq!(
        cannelloni::decode(&[2, 0, 0, 0, 1, 0, 0, 0, 0x80, 0, 0xEE]),
        Err(E::Trailing(1))
    );
}
