//! The simulated EPOS4 on its own: factory defaults, NMT, the SDO server's abort codes and
//! the object rules of EPOS4 Firmware Specification, PDO length errors.

use super::Cia402State;
use super::device::{DriveDevice, DriveDeviceConfig};
use super::emcy::Emcy;
use super::frame::{CanFrame, NodeId};
use super::nmt::{Heartbeat, NmtCommand, NmtCommandSpecifier as Cs, NmtState};
use super::sdo::{SdoAbortCode, SdoCommand, SdoData, SdoReply, SdoRequest, SdoResponse};

const MS: u64 = 1_000_000;

fn device() -> DriveDevice {
    let mut d = DriveDevice::new(&DriveDeviceConfig::default()).unwrap();
    d.power_on(0);
    d
}

fn drain(d: &mut DriveDevice) -> Vec<CanFrame> {
    std::iter::from_fn(|| d.poll_transmit()).collect()
}

fn sdo(d: &mut DriveDevice, index: u16, sub: u8, command: SdoCommand) -> Option<SdoReply> {
    drain(d);
    let node = d.node_id();
    d.handle_frame(
        MS,
        &SdoRequest {
            node,
            index,
            sub,
            command,
        }
        .emit(),
    );
    let out = drain(d);
    out.iter()
        .find_map(|f| SdoResponse::parse(f).ok())
        .map(|r| {
            assert_eq!((r.index, r.sub), (index, sub));
            r.reply
        })
}

fn write(d: &mut DriveDevice, index: u16, sub: u8, data: SdoData) -> Result<(), SdoAbortCode> {
    match sdo(d, index, sub, SdoCommand::Download(data)) {
        Some(SdoReply::DownloadAck) => Ok(()),
        Some(SdoReply::Abort(a)) => Err(a),
        other => panic!("unexpected reply {other:?}"),
    }
}

fn read(d: &mut DriveDevice, index: u16, sub: u8) -> Result<SdoData, SdoAbortCode> {
    match sdo(d, index, sub, SdoCommand::Upload) {
        Some(SdoReply::Upload(v)) => Ok(v),
        Some(SdoReply::Abort(a)) => Err(a),
        other => panic!("unexpected reply {other:?}"),
    }
}

fn nmt(d: &mut DriveDevice, cs: Cs) {
    let node = d.node_id();
    d.handle_frame(MS, &NmtCommand::to(cs, node).emit());
}

#[test]
fn power_on_sends_boot_up_and_idles_in_switch_on_disabled() {
    let mut d = DriveDevice::new(&DriveDeviceConfig::default()).unwrap();
    d.power_on(0);
    assert_eq!(drain(&mut d), [CanFrame::new(0x701, &[0x00]).unwrap()]);
    assert_eq!(d.nmt_state(), NmtState::PreOperational);
    assert_eq!(d.state(), Cia402State::SwitchOnDisabled);
    assert_eq!(d.statusword().state(), Some(Cia402State::SwitchOnDisabled));
    assert_eq!(d.poll_timeout(), None); // factory: no heartbeat producer, no consumer
}

#[test]
fn factory_defaults_are_the_real_drives() {
    let d = device();
    let od = |i, s| d.read_object(i, s).unwrap();
    assert_eq!(od(0x1000, 0), 0x0002_0192);
    assert_eq!(od(0x1018, 1), 0xFB);
    assert_eq!(od(0x1016, 0), 2);
    assert_eq!((od(0x1016, 1), od(0x1016, 2)), (0, 0)); // no heartbeat consumer
    assert_eq!(od(0x1017, 0), 0);
    assert_eq!(od(0x60C2, 1), 0); // no RPDO timeout
    assert_eq!(od(0x6007, 0), 3);
    assert_eq!(od(0x605A, 0), 6);
    assert_eq!(od(0x605E, 0), 2);
    assert_eq!(od(0x6060, 0), 1); // PPM
    assert_eq!(od(0x6080, 0), 50_000);
    assert_eq!(od(0x6085, 0), 10_000);
    assert_eq!(od(0x60A9, 0), 0x00B4_4700); // rpm
    for (i, cob) in [
        (0x1400, 0x201),
        (0x1401, 0x301),
        (0x1402, 0x401),
        (0x1403, 0x501),
    ] {
        assert_eq!(od(i, 1), cob, "RPDOs are all valid at the factory");
    }
    assert_eq!(od(0x1800, 1), 0x4000_0181);
    assert_eq!(od(0x1801, 1), 0xC000_0281);
    assert_eq!(od(0x1603, 2), 0x60FF_0020);
    assert_eq!(od(0x1800, 3), 10);
}

#[test]
fn sdo_server_abort_codes() {
    let mut d = device();
    assert_eq!(read(&mut d, 0x2222, 0), Err(SdoAbortCode::NO_OBJECT));
    assert_eq!(read(&mut d, 0x6040, 5), Err(SdoAbortCode::NO_SUB_INDEX));
    assert_eq!(
        write(&mut d, 0x6041, 0, SdoData::u16(0x27)),
        Err(SdoAbortCode::READ_ONLY)
    );
    assert_eq!(
        write(&mut d, 0x1000, 0, SdoData::u32(0)),
        Err(SdoAbortCode::READ_ONLY)
    );
    assert_eq!(
        write(&mut d, 0x6040, 0, SdoData::u8(6)),
        Err(SdoAbortCode::LENGTH_MISMATCH)
    );
    assert_eq!(
        write(&mut d, 0x6080, 0, SdoData::u32(60_000)),
        Err(SdoAbortCode::VALUE_RANGE)
    );
    assert_eq!(
        write(&mut d, 0x6060, 0, SdoData::i8(2)),
        Err(SdoAbortCode::VALUE_RANGE)
    ); // not in 0x6502
    assert_eq!(
        write(&mut d, 0x1016, 1, SdoData::u32(0x0100_0000)),
        Err(SdoAbortCode::VALUE_RANGE)
    );
    assert_eq!(
        write(&mut d, 0x1003, 0, SdoData::u8(1)),
        Err(SdoAbortCode::VALUE_RANGE)
    );
    assert_eq!(
        write(&mut d, 0x1010, 1, SdoData::u32(1)),
        Err(SdoAbortCode::CANNOT_STORE)
    );
    assert_eq!(write(&mut d, 0x6060, 0, SdoData::i8(9)), Ok(()));
    assert_eq!(read(&mut d, 0x6061, 0), Ok(SdoData::i8(9)));
    assert_eq!(read(&mut d, 0x6041, 0).map(|v| v.raw() & 0x4F), Ok(0x40));
    // segmented download is outside the subset: command specifier unknown
    let node = d.node_id();
    d.handle_frame(
        MS,
        &CanFrame::new(0x601, &[0x21, 0x08, 0x10, 0, 5, 0, 0, 0]).unwrap(),
    );
    let r = drain(&mut d)
        .iter()
        .find_map(|f| SdoResponse::parse(f).ok())
        .unwrap();
    assert_eq!(
        (r.node, r.reply),
        (node, SdoReply::Abort(SdoAbortCode::UNKNOWN_COMMAND))
    );
    // DLC 7: ignored, no answer (as the real drive, EPOS4 Firmware Specification [V])
    d.handle_frame(
        MS,
        &CanFrame::new(0x601, &[0x40, 0x41, 0x60, 0, 0, 0, 0]).unwrap(),
    );
    assert!(drain(&mut d).is_empty());
    // a request for node 2 is not ours
    d.handle_frame(
        MS,
        &CanFrame::new(0x602, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0]).unwrap(),
    );
    assert!(drain(&mut d).is_empty());
}

#[test]
fn pdo_mapping_rules() {
    let mut d = device();
    // mapping edits while the PDO is valid
    assert_eq!(
        write(&mut d, 0x1600, 0, SdoData::u8(0)),
        Err(SdoAbortCode::DEVICE_STATE)
    );
    write(&mut d, 0x1400, 1, SdoData::u32(0x8000_0201)).unwrap();
    // entries need sub 0 = 0 first
    assert_eq!(
        write(&mut d, 0x1600, 1, SdoData::u32(0x6040_0010)),
        Err(SdoAbortCode::SUB0_MUST_BE_ZERO)
    );
    write(&mut d, 0x1600, 0, SdoData::u8(0)).unwrap();
    write(&mut d, 0x1600, 1, SdoData::u32(0x1000_0020)).unwrap();
    assert_eq!(
        write(&mut d, 0x1600, 0, SdoData::u8(1)),
        Err(SdoAbortCode::NOT_MAPPABLE)
    );
    write(&mut d, 0x1600, 1, SdoData::u32(0x6041_0010)).unwrap(); // read-only in an RPDO
    assert_eq!(
        write(&mut d, 0x1600, 0, SdoData::u8(1)),
        Err(SdoAbortCode::NOT_MAPPABLE)
    );
    write(&mut d, 0x1600, 1, SdoData::u32(0x6040_0008)).unwrap(); // 8 bits of a u16
    assert_eq!(
        write(&mut d, 0x1600, 0, SdoData::u8(1)),
        Err(SdoAbortCode::PARAMETER_INCOMPATIBLE)
    );
    for s in 1..=3 {
        write(&mut d, 0x1600, s, SdoData::u32(0x60FF_0020)).unwrap();
    }
    assert_eq!(
        write(&mut d, 0x1600, 0, SdoData::u8(3)),
        Err(SdoAbortCode::PDO_TOO_LONG)
    );
    assert_eq!(write(&mut d, 0x1600, 0, SdoData::u8(2)), Ok(()));
    // the CAN-ID cannot change while valid; RTR-less TPDO only
    assert_eq!(write(&mut d, 0x1400, 1, SdoData::u32(0x0000_0202)), Ok(())); // invalid → valid, new id
    assert_eq!(
        write(&mut d, 0x1400, 1, SdoData::u32(0x0000_0203)),
        Err(SdoAbortCode::VALUE_RANGE)
    );
    assert_eq!(
        write(&mut d, 0x1800, 1, SdoData::u32(0x0000_0181)),
        Err(SdoAbortCode::VALUE_RANGE)
    );
    assert_eq!(
        write(&mut d, 0x1800, 3, SdoData::u16(0)),
        Err(SdoAbortCode::DEVICE_STATE)
    ); // inhibit while valid
    // nothing of this in Operational
    nmt(&mut d, Cs::Start);
    assert_eq!(
        write(&mut d, 0x1401, 1, SdoData::u32(0x8000_0301)),
        Err(SdoAbortCode::DEVICE_STATE)
    );
}

#[test]
fn power_disabled_objects_are_refused_with_the_power_stage_on() {
    let mut d = device();
    write(&mut d, 0x3001, 1, SdoData::u32(8000)).unwrap();
    for cw in [0x06u16, 0x07, 0x0F] {
        write(&mut d, 0x6040, 0, SdoData::u16(cw)).unwrap();
    }
    assert_eq!(d.state(), Cia402State::OperationEnabled);
    assert_eq!(
        write(&mut d, 0x3001, 1, SdoData::u32(9000)),
        Err(SdoAbortCode::DEVICE_STATE)
    );
    assert_eq!(d.read_object(0x3001, 1), Ok(8000));
}

#[test]
fn nmt_states_gate_sdo_and_pdo() {
    let mut d = device();
    nmt(&mut d, Cs::Stop);
    assert_eq!(d.nmt_state(), NmtState::Stopped);
    assert_eq!(sdo(&mut d, 0x1000, 0, SdoCommand::Upload), None); // no SDO in Stopped
    nmt(&mut d, Cs::EnterPreOperational);
    assert!(read(&mut d, 0x1000, 0).is_ok());
    // a PDO in Pre-operational is ignored
    d.handle_frame(MS, &CanFrame::new(0x201, &[0x06, 0x00]).unwrap());
    assert_eq!(d.state(), Cia402State::SwitchOnDisabled);
    nmt(&mut d, Cs::Start);
    d.handle_frame(MS, &CanFrame::new(0x201, &[0x06, 0x00]).unwrap()); // factory RPDO1: cw, type 255
    assert_eq!(d.state(), Cia402State::ReadyToSwitchOn);
    // NMT for another node or with a bad specifier does nothing
    d.handle_frame(MS, &CanFrame::new(0x000, &[0x02, 0x05]).unwrap());
    d.handle_frame(MS, &CanFrame::new(0x000, &[0x03, 0x01]).unwrap());
    assert_eq!(d.nmt_state(), NmtState::Operational);
}

#[test]
fn resets_restore_saved_values() {
    let mut d = device();
    write(&mut d, 0x1017, 0, SdoData::u16(50)).unwrap();
    write(&mut d, 0x6060, 0, SdoData::i8(9)).unwrap();
    nmt(&mut d, Cs::ResetCommunication);
    assert_eq!(
        drain(&mut d).first().copied(),
        Some(CanFrame::new(0x701, &[0]).unwrap())
    );
    assert_eq!(d.read_object(0x1017, 0), Ok(0)); // communication object: back to saved
    assert_eq!(d.read_object(0x6060, 0), Ok(9)); // application object: kept
    // save, then a full reset keeps it
    write(&mut d, 0x1017, 0, SdoData::u16(50)).unwrap();
    write(&mut d, 0x1010, 1, SdoData::u32(0x6576_6173)).unwrap();
    nmt(&mut d, Cs::ResetNode);
    assert_eq!(d.read_object(0x1017, 0), Ok(50));
    // "load" restores the factory set at the next reset
    write(&mut d, 0x1011, 1, SdoData::u32(0x6461_6F6C)).unwrap();
    nmt(&mut d, Cs::ResetNode);
    assert_eq!(d.read_object(0x1017, 0), Ok(0));
    assert_eq!(d.read_object(0x6060, 0), Ok(1));
}

#[test]
fn heartbeat_producer_and_consumer_arming() {
    let mut d = device();
    write(&mut d, 0x1017, 0, SdoData::u16(20)).unwrap();
    write(&mut d, 0x1016, 1, SdoData::u32(0x007F_0064)).unwrap();
    drain(&mut d);
    d.handle_timeout(21 * MS);
    assert_eq!(drain(&mut d), [CanFrame::new(0x701, &[0x7F]).unwrap()]);
    // not armed by silence, nor by a boot-up
    d.handle_frame(
        30 * MS,
        &Heartbeat {
            node: NodeId::new(0x7F).unwrap(),
            state: NmtState::BootUp,
        }
        .emit(),
    );
    d.handle_timeout(500 * MS);
    assert!(drain(&mut d).iter().all(|f| Emcy::parse(f).is_err()));
    // armed by the first heartbeat; 100 ms of silence → EMCY 0x8130
    d.handle_frame(
        500 * MS,
        &Heartbeat {
            node: NodeId::new(0x7F).unwrap(),
            state: NmtState::Operational,
        }
        .emit(),
    );
    d.handle_timeout(599 * MS);
    assert!(drain(&mut d).iter().all(|f| Emcy::parse(f).is_err()));
    d.handle_timeout(600 * MS);
    let emcy: Vec<Emcy> = drain(&mut d)
        .iter()
        .filter_map(|f| Emcy::parse(f).ok())
        .collect();
    assert_eq!(emcy.len(), 1);
    assert_eq!((emcy[0].error_code, emcy[0].error_register), (0x8130, 0x11));
    assert_eq!(d.state(), Cia402State::Fault); // was Switch on disabled: no ramp needed
    // a fault reset is ignored until Reset Communication
    for cw in [0x00u16, 0x80] {
        write(&mut d, 0x6040, 0, SdoData::u16(cw)).unwrap();
    }
    assert_eq!(d.state(), Cia402State::Fault);
    nmt(&mut d, Cs::ResetCommunication);
    for cw in [0x00u16, 0x80] {
        write(&mut d, 0x6040, 0, SdoData::u16(cw)).unwrap();
    }
    assert_eq!(d.state(), Cia402State::SwitchOnDisabled);
    assert_eq!(d.read_object(0x1003, 1), Ok(0x8130)); // the history survives the reset
}

#[test]
fn short_rpdo_raises_a_pdo_length_error() {
    let mut d = device();
    nmt(&mut d, Cs::Start);
    drain(&mut d);
    d.handle_frame(MS, &CanFrame::new(0x201, &[0x06]).unwrap()); // factory RPDO1 maps 2 bytes
    let codes: Vec<u16> = drain(&mut d)
        .iter()
        .filter_map(|f| Emcy::parse(f).ok())
        .map(|e| e.error_code)
        .collect();
    assert_eq!(codes, [0x8210]);
    assert_eq!(d.state(), Cia402State::Fault);
}
