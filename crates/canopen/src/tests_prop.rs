//! Property tests: every decoder is total (any frame or datagram gives `Ok` or `Err`, never a
//! panic), encoders round-trip, and arbitrary malformed or misaddressed frames never command
//! an enabled drive nor make the host command anything new.

use std::sync::OnceLock;

use proptest::prelude::*;

use super::cannelloni;
use super::device::DriveDevice;
use super::emcy::Emcy;
use super::frame::{CanFrame, NodeId, classify};
use super::host::DriveHost;
use super::host_config::DriveHostConfig;
use super::nmt::{Heartbeat, NmtCommand, Sync};
use super::pdo::{Rpdo1, Tpdo1, Tpdo2};
use super::sdo::{SdoAbortCode, SdoCommand, SdoData, SdoReply, SdoRequest, SdoResponse};
use super::tests_pair::{MS, Pair};
use super::{Cia402State, Controlword, Statusword};

fn arb_frame() -> impl Strategy<Value = CanFrame> {
    (0u16..=0x7FF, proptest::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, d)| CanFrame::new(id, &d).unwrap())
}

/// Frames biased towards the identifiers node 1 listens to.
fn arb_frame_near_node1() -> impl Strategy<Value = CanFrame> {
    let id = prop_oneof![
        Just(0x000u16),
        Just(0x080),
        Just(0x081),
        Just(0x181),
        Just(0x201),
        Just(0x301),
        Just(0x401),
        Just(0x501),
        Just(0x581),
        Just(0x601),
        Just(0x701),
        Just(0x77F),
        0u16..=0x7FF
    ];
    (id, proptest::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, d)| CanFrame::new(id, &d).unwrap())
}

/// A frame that is not a well-formed NMT, SDO request, RPDO1 or host heartbeat for node 1
/// (SYNC is allowed: it only applies what was latched).
fn is_wellformed_for_node1(f: &CanFrame) -> bool {
    matches!(
        (f.id(), f.len()),
        (0x000, 2) | (0x201, 6) | (0x601, 8) | (0x77F, 1)
    )
}

fn arb_node() -> impl Strategy<Value = NodeId> {
    (1u8..=127).prop_map(|n| NodeId::new(n).unwrap())
}

fn arb_data() -> impl Strategy<Value = SdoData> {
    (1u8..=4, any::<u32>()).prop_map(|(l, r)| SdoData::new(l, r).unwrap())
}

/// A drive enabled at 1000 rpm by the host, and the host, frozen right after a cycle.
fn enabled_snapshot() -> &'static (DriveHost, DriveDevice, u64) {
    static SNAP: OnceLock<(DriveHost, DriveDevice, u64)> = OnceLock::new();
    SNAP.get_or_init(|| {
        let mut p = Pair::enabled(&DriveHostConfig::default());
        p.host.set_target_rpm(1000.0);
        p.run_ms(100);
        assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 1000.0);
        (p.host.clone(), p.dev.clone(), p.now_ns)
    })
}

/// One cannelloni frame record (id u32 BE, length, data), biased towards node 1's
/// identifiers and with lengths and ids that are sometimes invalid.
fn arb_record() -> impl Strategy<Value = Vec<u8>> {
    let id = prop_oneof![
        Just(0x000u32),
        Just(0x080),
        Just(0x201),
        Just(0x501),
        Just(0x601),
        Just(0x77F),
        0u32..=0x7FF,
        any::<u32>()
    ];
    let len = prop_oneof![9 => 0u8..=8, 1 => any::<u8>()];
    (id, len, proptest::collection::vec(any::<u8>(), 0..=8)).prop_map(|(id, len, data)| {
        let mut r = id.to_be_bytes().to_vec();
        r.push(len);
        r.extend_from_slice(&data);
        r
    })
}

/// Datagrams with a valid header (sometimes a wrong count: `extra` 1 is right) and arbitrary
/// records, most of which decode.
fn arb_datagram() -> impl Strategy<Value = Vec<u8>> {
    (
        any::<u8>(),
        prop_oneof![8 => Just(1u16), 1 => Just(0), 1 => Just(2)],
        proptest::collection::vec(arb_record(), 0..12),
    )
        .prop_map(|(seq, extra, records)| {
            let count = records.len() as u16 + extra;
            let mut d = vec![2u8, 0, seq];
            d.extend_from_slice(&count.saturating_sub(1).to_be_bytes());
            for r in records {
                d.extend_from_slice(&r);
            }
            d
        })
}

proptest! {
    // no regression files outside this module: failures print their minimal input instead
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn every_can_decoder_is_total(f in arb_frame(), n in arb_node()) {
        let _ = classify(f.id());
        let _ = f.to_string();
        let _ = NmtCommand::parse(&f);
        let _ = Heartbeat::parse(&f);
        let _ = Sync::parse(&f);
        let _ = Emcy::parse(&f).map(|e| e.text());
        let _ = SdoRequest::parse(&f);
        let _ = SdoResponse::parse(&f);
        let _ = Rpdo1::parse(&f, n);
        let _ = Tpdo1::parse(&f, n).map(|t| t.statusword.state());
        let _ = Tpdo2::parse(&f, n);
        let _ = Statusword(u16::from_le_bytes([f.raw_data()[0], f.raw_data()[1]])).state();
        let _ = Controlword(u16::from_le_bytes([f.raw_data()[0], f.raw_data()[1]])).command();
    }

    #[test]
    fn sdo_frames_round_trip(node in arb_node(), index: u16, sub: u8, data in arb_data(), code: u32, which in 0u8..3) {
        let command = [SdoCommand::Download(data), SdoCommand::Upload, SdoCommand::Abort(SdoAbortCode(code))][usize::from(which)];
        let rq = SdoRequest { node, index, sub, command };
        prop_assert_eq!(SdoRequest::parse(&rq.emit()), Ok(rq));
        let reply = [SdoReply::Upload(data), SdoReply::DownloadAck, SdoReply::Abort(SdoAbortCode(code))][usize::from(which)];
        let rs = SdoResponse { node, index, sub, reply };
        prop_assert_eq!(SdoResponse::parse(&rs.emit()), Ok(rs));
        prop_assert_eq!(rq.emit().len(), 8);
    }

    #[test]
    fn pdo_and_emcy_frames_round_trip(node in arb_node(), cw: u16, v: i32, pos: i32, t: i16, code: u16, reg: u8, vendor: [u8; 5]) {
        let r = Rpdo1 { node, controlword: Controlword(cw), target_velocity_rpm: v };
        prop_assert_eq!(Rpdo1::parse(&r.emit(), node), Ok(r));
        let t1 = Tpdo1 { node, statusword: Statusword(cw), velocity_actual_rpm: v };
        prop_assert_eq!(Tpdo1::parse(&t1.emit(), node), Ok(t1));
        let t2 = Tpdo2 { node, position_actual_inc: pos, torque_actual_permille: t, error_code: code };
        prop_assert_eq!(Tpdo2::parse(&t2.emit(), node), Ok(t2));
        let e = Emcy { node, error_code: code, error_register: reg, vendor };
        prop_assert_eq!(Emcy::parse(&e.emit()), Ok(e));
    }

    #[test]
    fn cannelloni_decode_is_total(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
        let _ = cannelloni::decode(&bytes);
        let mut header = vec![2u8, 0, 0, 0, 3];
        header.extend_from_slice(&bytes);
        let _ = cannelloni::decode(&header);
    }

    #[test]
    fn cannelloni_round_trips_and_survives_mutation(
        seq: u8,
        frames in proptest::collection::vec(arb_frame(), 1..20),
        at: usize,
        byte: u8,
        cut: usize,
    ) {
        let mut d = Vec::new();
        cannelloni::encode(seq, &frames, &mut d);
        let back = cannelloni::decode(&d).unwrap();
        prop_assert_eq!((back.seq, back.frames, back.skipped), (seq, frames, 0));
        let mut m = d.clone();
        let i = at % m.len();
        m[i] = byte;
        let _ = cannelloni::decode(&m);
        let _ = cannelloni::decode(&d[..cut % (d.len() + 1)]);
    }

    #[test]
    fn malformed_frames_never_command_an_enabled_drive(
        frames in proptest::collection::vec(arb_frame_near_node1().prop_filter("well-formed for node 1", |f| !is_wellformed_for_node1(f)), 1..40)
    ) {
        let (_, dev0, now) = enabled_snapshot();
        let mut dev = dev0.clone();
        let mut emcy = Vec::new();
        for f in &frames {
            dev.handle_frame(*now, f);
            while let Some(out) = dev.poll_transmit() {
                if let Ok(e) = Emcy::parse(&out) { emcy.push(e.error_code); }
            }
            // target and controlword are only ever written by a well-formed RPDO1 or SDO
            prop_assert_eq!(dev.read_object(0x60FF, 0), Ok(1000));
            prop_assert_eq!(dev.read_object(0x6040, 0), Ok(0x000F));
            let cmd = dev.velocity_command_rpm(*now + 5 * MS);
            match dev.state() {
                Cia402State::OperationEnabled => prop_assert_eq!(cmd, 1000.0),
                // the only other outcome: the EPOS4's PDO length error (0x8210) → quick stop
                s => {
                    prop_assert!(matches!(s, Cia402State::FaultReactionActive | Cia402State::Fault), "state {:?}", s);
                    prop_assert!((0.0..1000.0).contains(&cmd), "command {} rpm", cmd);
                    prop_assert!(!emcy.is_empty() && emcy.iter().all(|&c| c == 0x8210), "EMCY {:?}", emcy);
                }
            }
        }
    }

    #[test]
    fn arbitrary_frames_never_make_the_host_command_anything_new(frames in proptest::collection::vec(arb_frame_near_node1(), 1..40)) {
        let (host0, _, now) = enabled_snapshot();
        let mut host = host0.clone();
        for (i, f) in frames.iter().enumerate() {
            let t = *now + i as u64 * 1000;
            host.handle_frame(t, f);
            host.cycle(t);
            while let Some(out) = host.poll_transmit() {
                prop_assert!(matches!(out.id(), 0x000 | 0x080 | 0x201 | 0x601 | 0x77F), "host sent {}", out);
                if let Ok(r) = Rpdo1::parse(&out, NodeId::new(1).unwrap()) {
                    prop_assert!(matches!(r.target_velocity_rpm, 0 | 1000), "target {}", r.target_velocity_rpm);
                    prop_assert!(r.controlword.0 == 0x000F || r.target_velocity_rpm == 0);
                }
            }
            while host.poll_event().is_some() {}
        }
    }

    #[test]
    fn decoded_arbitrary_datagrams_never_enable_the_drive_nor_move_the_host(
        datagrams in proptest::collection::vec(arb_datagram(), 1..8)
    ) {
        let mut dev = DriveDevice::new(&super::device::DriveDeviceConfig::default()).unwrap();
        dev.power_on(0);
        let (host0, _, now) = enabled_snapshot();
        let mut host = host0.clone();
        let node = NodeId::new(1).unwrap();
        for (i, d) in datagrams.iter().enumerate() {
            let Ok(dg) = cannelloni::decode(d) else { continue };
            let t = (i as u64 + 1) * MS;
            for f in &dg.frames {
                dev.handle_frame(t, f);
                dev.handle_timeout(t);
                while dev.poll_transmit().is_some() {}
                prop_assert_ne!(dev.state(), Cia402State::OperationEnabled);
                prop_assert_eq!(dev.velocity_command_rpm(t), 0.0);
                let ht = *now + t;
                host.handle_frame(ht, f);
                host.cycle(ht);
                while let Some(out) = host.poll_transmit() {
                    if let Ok(r) = Rpdo1::parse(&out, node) {
                        prop_assert!(matches!(r.target_velocity_rpm, 0 | 1000), "target {}", r.target_velocity_rpm);
                        prop_assert!(r.controlword.0 == 0x000F || r.target_velocity_rpm == 0);
                    }
                }
                while host.poll_event().is_some() {}
            }
        }
    }
}
