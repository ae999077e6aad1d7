//! Golden byte vectors, both directions: every frame kind against the hex of CiA 301
//! and §5 (node 1, host heartbeat id 0x7F). `emit` is compared byte for byte (padding
//! included: `raw_data` must be zero past the DLC), then `parse` must give the value back.

use super::emcy::{self, Emcy};
use super::frame::{CanFrame, CobFunction, DecodeError, NodeId, PdoNum, classify};
use super::host_config::DriveHostConfig;
use super::host_script::startup_script;
use super::nmt::{Heartbeat, NmtCommand, NmtCommandSpecifier as Cs, NmtState, Sync};
use super::pdo::{Rpdo1, Tpdo1, Tpdo2};
use super::sdo::{SdoAbortCode, SdoCommand, SdoData, SdoReply, SdoRequest, SdoResponse};
use super::{Controlword, Statusword};

/// Parses candump notation with optional spaces, `601#2F 60 60 00 09 00 00 00`. Written here,
/// independently of the codecs.
fn hex(s: &str) -> CanFrame {
    let (id, data) = s.split_once('#').expect("test vector has '#'");
    let id = u16::from_str_radix(id, 16).expect("test vector id is hex");
    let digits: String = data.chars().filter(|c| !c.is_whitespace()).collect();
    let bytes: Vec<u8> = (0..digits.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&digits[i..i + 2], 16).expect("test vector data is hex"))
        .collect();
    CanFrame::new(id, &bytes).expect("test vector is a valid frame")
}

fn node1() -> NodeId {
    NodeId::new(1).unwrap()
}

/// `emit` equals the vector, including zero padding after the DLC.
fn assert_emits(frame: CanFrame, vector: &str) {
    let want = hex(vector);
    assert_eq!(frame, want, "emitted {frame}, vector {vector}");
    let raw = frame.raw_data();
    assert!(
        raw[usize::from(frame.len())..].iter().all(|&b| b == 0),
        "padding of {frame}"
    );
}

#[test]
fn display_is_candump_compact() {
    let f = hex("601#2F 60 60 00 09 00 00 00");
    assert_eq!(f.to_string(), "601#2F60600009000000");
    assert_eq!(hex("080#").to_string(), "080#");
}

#[test]
fn cob_ids_of_the_predefined_connection_set() {
    let n = NodeId::new(5).unwrap();
    assert_eq!(n.emcy(), 0x085);
    let t: Vec<u16> = PdoNum::ALL.iter().map(|&p| n.tpdo(p)).collect();
    let r: Vec<u16> = PdoNum::ALL.iter().map(|&p| n.rpdo(p)).collect();
    assert_eq!(t, [0x185, 0x285, 0x385, 0x485]);
    assert_eq!(r, [0x205, 0x305, 0x405, 0x505]);
    assert_eq!(
        (n.sdo_tx(), n.sdo_rx(), n.heartbeat()),
        (0x585, 0x605, 0x705)
    );
    assert_eq!(classify(0x000), CobFunction::Nmt);
    assert_eq!(classify(0x080), CobFunction::Sync);
    assert_eq!(classify(0x485), CobFunction::Tpdo(PdoNum::P4, n));
    assert_eq!(classify(0x7E5), CobFunction::Other); // LSS master
    assert!(NodeId::new(0).is_err() && NodeId::new(128).is_err());
    assert!(CanFrame::new(0x800, &[]).is_err() && CanFrame::new(1, &[0; 9]).is_err());
}

#[test]
fn nmt_commands() {
    for (cs, v) in [
        (Cs::ResetCommunication, "000#82 01"),
        (Cs::Start, "000#01 01"),
        (Cs::Stop, "000#02 01"),
        (Cs::EnterPreOperational, "000#80 01"),
        (Cs::ResetNode, "000#81 01"),
    ] {
        let cmd = NmtCommand::to(cs, node1());
        assert_emits(cmd.emit(), v);
        assert_eq!(NmtCommand::parse(&hex(v)), Ok(cmd));
    }
    assert!(matches!(
        NmtCommand::parse(&hex("000#03 01")),
        Err(DecodeError::BadField { .. })
    ));
    assert!(matches!(
        NmtCommand::parse(&hex("000#01")),
        Err(DecodeError::WrongLength { .. })
    ));
}

#[test]
fn sync_and_heartbeats() {
    assert_emits(Sync::default().emit(), "080#");
    assert_eq!(Sync::parse(&hex("080#")), Ok(Sync { counter: None }));
    assert_eq!(Sync::parse(&hex("080#07")), Ok(Sync { counter: Some(7) }));
    for (node, state, v) in [
        (1, NmtState::BootUp, "701#00"),
        (1, NmtState::Operational, "701#05"),
        (1, NmtState::PreOperational, "701#7F"),
        (1, NmtState::Stopped, "701#04"),
        (0x7F, NmtState::Operational, "77F#05"),
    ] {
        let hb = Heartbeat {
            node: NodeId::new(node).unwrap(),
            state,
        };
        assert_emits(hb.emit(), v);
        assert_eq!(Heartbeat::parse(&hex(v)), Ok(hb));
    }
    assert!(Heartbeat::parse(&hex("701#85")).is_err()); // toggle bit / undefined state
}

#[test]
fn sdo_upload_requests_and_responses() {
    // read device type 0x1000 → 0x00020192; vendor ID 0x1018:01 → 0xFB; statusword 0x0040
    for (index, sub, req, resp, value) in [
        (
            0x1000,
            0,
            "601#40 00 10 00 00 00 00 00",
            "581#43 00 10 00 92 01 02 00",
            SdoData::u32(0x0002_0192),
        ),
        (
            0x1018,
            1,
            "601#40 18 10 01 00 00 00 00",
            "581#43 18 10 01 FB 00 00 00",
            SdoData::u32(0xFB),
        ),
        (
            0x6041,
            0,
            "601#40 41 60 00 00 00 00 00",
            "581#4B 41 60 00 40 00 00 00",
            SdoData::u16(0x0040),
        ),
    ] {
        let rq = SdoRequest {
            node: node1(),
            index,
            sub,
            command: SdoCommand::Upload,
        };
        assert_emits(rq.emit(), req);
        assert_eq!(SdoRequest::parse(&hex(req)), Ok(rq));
        let rs = SdoResponse {
            node: node1(),
            index,
            sub,
            reply: SdoReply::Upload(value),
        };
        assert_emits(rs.emit(), resp);
        assert_eq!(SdoResponse::parse(&hex(resp)), Ok(rs));
    }
    // 0x42: expedited, size not indicated → 4 bytes
    let r = SdoResponse::parse(&hex("581#42 00 10 00 92 01 02 00")).unwrap();
    assert_eq!(r.reply, SdoReply::Upload(SdoData::u32(0x0002_0192)));
    // 0x41: segmented upload is outside the subset
    assert!(matches!(
        SdoResponse::parse(&hex("581#41 08 10 00 05 00 00 00")),
        Err(DecodeError::Unsupported { .. })
    ));
}

#[test]
fn sdo_download_requests_and_confirmation() {
    for (index, sub, data, v) in [
        (0x6060, 0, SdoData::i8(9), "601#2F 60 60 00 09 00 00 00"),
        (0x60C2, 1, SdoData::u8(2), "601#2F C2 60 01 02 00 00 00"),
        (0x60C2, 2, SdoData::i8(-3), "601#2F C2 60 02 FD 00 00 00"),
        (0x6080, 0, SdoData::u32(5000), "601#23 80 60 00 88 13 00 00"),
        (0x1017, 0, SdoData::u16(20), "601#2B 17 10 00 14 00 00 00"),
        (
            0x1016,
            1,
            SdoData::u32(0x007F_0064),
            "601#23 16 10 01 64 00 7F 00",
        ),
        (0x6007, 0, SdoData::i16(3), "601#2B 07 60 00 03 00 00 00"),
        (0x605A, 0, SdoData::i16(6), "601#2B 5A 60 00 06 00 00 00"),
    ] {
        let rq = SdoRequest {
            node: node1(),
            index,
            sub,
            command: SdoCommand::Download(data),
        };
        assert_emits(rq.emit(), v);
        assert_eq!(SdoRequest::parse(&hex(v)), Ok(rq));
    }
    let ack = SdoResponse {
        node: node1(),
        index: 0x6060,
        sub: 0,
        reply: SdoReply::DownloadAck,
    };
    assert_emits(ack.emit(), "581#60 60 60 00 00 00 00 00");
    assert_eq!(
        SdoResponse::parse(&hex("581#60 60 60 00 00 00 00 00")),
        Ok(ack)
    );
    assert_eq!(SdoData::i8(-3).signed(), -3);
}

#[test]
fn sdo_abort_both_directions() {
    let v = "581#80 60 60 00 30 00 09 06";
    let rs = SdoResponse {
        node: node1(),
        index: 0x6060,
        sub: 0,
        reply: SdoReply::Abort(SdoAbortCode::VALUE_RANGE),
    };
    assert_emits(rs.emit(), v);
    assert_eq!(SdoResponse::parse(&hex(v)), Ok(rs));
    let rq = SdoRequest {
        node: node1(),
        index: 0x6060,
        sub: 0,
        command: SdoCommand::Abort(SdoAbortCode::TIMEOUT),
    };
    assert_emits(rq.emit(), "601#80 60 60 00 00 00 04 05");
    assert_eq!(
        SdoAbortCode(0x0609_0030).to_string(),
        "abort 0x06090030, value range exceeded"
    );
    assert_eq!(
        SdoAbortCode::NO_OBJECT.text(),
        "object does not exist in the object dictionary"
    );
    assert_eq!(
        SdoAbortCode::READ_ONLY.text(),
        "write of a read-only object"
    );
    // DLC 8 is required
    assert!(matches!(
        SdoResponse::parse(&hex("581#80 60 60 00 30 00 09")),
        Err(DecodeError::WrongLength { .. })
    ));
}

#[test]
fn startup_script_writes_the_rpdo1_remap_of_the_notes() {
    // docs/HARDWARE.md, drive start-up step 6, byte for byte, in order
    let expected = [
        "601#23 00 14 01 01 02 00 80",
        "601#2F 00 16 00 00 00 00 00",
        "601#23 00 16 01 10 00 40 60",
        "601#23 00 16 02 20 00 FF 60",
        "601#2F 00 16 00 02 00 00 00",
        "601#2F 00 14 02 01 00 00 00",
        "601#23 00 14 01 01 02 00 00",
    ];
    let frames: Vec<CanFrame> = startup_script(&DriveHostConfig::default(), node1())
        .iter()
        .filter(|s| matches!(s.index, 0x1400 | 0x1600))
        .map(|s| {
            let super::host_script::StepKind::Write(d) = s.kind else {
                panic!("the RPDO1 remap only writes")
            };
            SdoRequest {
                node: node1(),
                index: s.index,
                sub: s.sub,
                command: SdoCommand::Download(d),
            }
            .emit()
        })
        .collect();
    let want: Vec<CanFrame> = expected.iter().map(|v| hex(v)).collect();
    assert_eq!(frames, want);
}

#[test]
fn pdos_of_the_cycle() {
    // docs/HARDWARE.md, drive start-up: 201#0F 00 E8 03 00 00 commands +1000 rpm
    let r = Rpdo1 {
        node: node1(),
        controlword: Controlword::ENABLE_OPERATION,
        target_velocity_rpm: 1000,
    };
    assert_emits(r.emit(), "201#0F 00 E8 03 00 00");
    assert_eq!(Rpdo1::parse(&hex("201#0F 00 E8 03 00 00"), node1()), Ok(r));
    let neg = Rpdo1 {
        target_velocity_rpm: -1000,
        ..r
    };
    assert_emits(neg.emit(), "201#0F 00 18 FC FF FF");
    let t1 = Tpdo1 {
        node: node1(),
        statusword: Statusword(0x1237),
        velocity_actual_rpm: -1000,
    };
    assert_emits(t1.emit(), "181#37 12 18 FC FF FF");
    assert_eq!(Tpdo1::parse(&hex("181#37 12 18 FC FF FF"), node1()), Ok(t1));
    let t2 = Tpdo2 {
        node: node1(),
        position_actual_inc: 0x1234_5678,
        torque_actual_permille: -5,
        error_code: 0x8130,
    };
    assert_emits(t2.emit(), "281#78 56 34 12 FB FF 30 81");
    assert_eq!(
        Tpdo2::parse(&hex("281#78 56 34 12 FB FF 30 81"), node1()),
        Ok(t2)
    );
    // length is checked exactly; another node's PDO is not ours
    assert!(matches!(
        Rpdo1::parse(&hex("201#0F 00 E8 03 00"), node1()),
        Err(DecodeError::WrongLength { .. })
    ));
    assert!(matches!(
        Rpdo1::parse(&hex("202#0F 00 E8 03 00 00"), node1()),
        Err(DecodeError::WrongId { .. })
    ));
}

#[test]
fn emcy_heartbeat_error_decodes_to_text() {
    // CiA 301: heartbeat lost on node 1 → 081#30 81 11 00 00 00 00 00
    let e = Emcy {
        node: node1(),
        error_code: 0x8130,
        error_register: emcy::register_for(0x8130),
        vendor: [0; 5],
    };
    assert_emits(e.emit(), "081#30 81 11 00 00 00 00 00");
    let back = Emcy::parse(&hex("081#30 81 11 00 00 00 00 00")).unwrap();
    assert_eq!(back, e);
    assert_eq!(
        back.text(),
        "CAN heartbeat error (heartbeat consumer or life guarding timeout)"
    );
    assert_eq!(emcy::describe(0x2310), "overcurrent");
    assert_eq!(
        emcy::describe(0x8250),
        "RPDO timeout (no PDO within the interpolation time period 0x60C2)"
    );
    assert_eq!(emcy::describe(0x7388), "position/Hall/SSI sensor error");
    assert!(emcy::describe(0x1234).starts_with("unknown error code"));
    assert!(Emcy::parse(&hex("081#30 81 11")).is_err());
    assert!(Emcy::parse(&hex("080#30 81 11 00 00 00 00 00")).is_err()); // that is SYNC's id
}
