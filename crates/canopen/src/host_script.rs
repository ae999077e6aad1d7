//! The start-up script of docs/HARDWARE.md, drive start-up as data: the SDO writes and read-back checks the host runs
//! in Pre-operational after NMT Reset Communication, each with a hint for the error message.

use super::frame::{NodeId, PdoNum};
use super::host_config::DriveHostConfig;
use super::pdo::{MapEntry, RPDO1_MAP, TPDO1_MAP, TPDO2_MAP};
use super::sdo::{SdoAbortCode, SdoData};

/// Device type of a CiA 402 servo drive (0x1000).
pub(crate) const DEVICE_TYPE_CIA402_SERVO: u32 = 0x0002_0192;
/// maxon motor ag (0x1018:01).
pub(crate) const VENDOR_MAXON: u32 = 0x0000_00FB;
/// Modes of operation: Cyclic Synchronous Velocity.
pub(crate) const MODE_CSV: i8 = 9;
const INVALID: u32 = 1 << 31;
const NO_RTR: u32 = 1 << 30;

/// What a step does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StepKind {
    /// Expedited download.
    Write(SdoData),
    /// Upload and compare with the value.
    Expect(u32),
    /// Upload and require these bits set.
    ExpectBits(u32),
}

/// One SDO transfer of the script.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Step {
    pub(crate) index: u16,
    pub(crate) sub: u8,
    pub(crate) kind: StepKind,
    /// The object's name.
    pub(crate) name: &'static str,
    /// What to check when this step fails.
    pub(crate) hint: &'static str,
}

const fn w(index: u16, sub: u8, data: SdoData, name: &'static str, hint: &'static str) -> Step {
    Step {
        index,
        sub,
        kind: StepKind::Write(data),
        name,
        hint,
    }
}

const PDO_HINT: &str = "PDO mapping is only possible in Pre-operational with the PDO disabled";

fn remap(steps: &mut Vec<Step>, comm: u16, cob: u32, tx: bool, map: &[MapEntry]) {
    let mapping = comm + 0x200;
    let flags = if tx { NO_RTR } else { 0 };
    steps.push(w(
        comm,
        1,
        SdoData::u32(INVALID | flags | cob),
        "PDO COB-ID (disable)",
        PDO_HINT,
    ));
    if tx {
        steps.push(w(comm, 3, SdoData::u16(0), "TPDO inhibit time", PDO_HINT));
    }
    steps.push(w(
        mapping,
        0,
        SdoData::u8(0),
        "PDO mapping count (clear)",
        PDO_HINT,
    ));
    for (s, e) in map.iter().enumerate() {
        steps.push(w(
            mapping,
            s as u8 + 1,
            SdoData::u32(e.raw()),
            "PDO mapping entry",
            PDO_HINT,
        ));
    }
    steps.push(w(
        mapping,
        0,
        SdoData::u8(map.len() as u8),
        "PDO mapping count",
        PDO_HINT,
    ));
    steps.push(w(
        comm,
        2,
        SdoData::u8(1),
        "PDO transmission type (every SYNC)",
        PDO_HINT,
    ));
    steps.push(w(
        comm,
        1,
        SdoData::u32(flags | cob),
        "PDO COB-ID (enable)",
        PDO_HINT,
    ));
}

/// The script for `cfg` (docs/HARDWARE.md, drive start-up steps 2–6; step 1, NMT Reset Communication, and steps 8–9,
/// heartbeat and NMT start, are the host's).
pub(crate) fn startup_script(cfg: &DriveHostConfig, node: NodeId) -> Vec<Step> {
    let mut s = vec![
        Step {
            index: 0x1000,
            sub: 0,
            kind: StepKind::Expect(DEVICE_TYPE_CIA402_SERVO),
            name: "device type",
            hint: "is this node an EPOS4 (a CiA 402 servo drive)? check node_id",
        },
        Step {
            index: 0x1018,
            sub: 1,
            kind: StepKind::Expect(VENDOR_MAXON),
            name: "vendor ID",
            hint: "is this node a maxon drive? check node_id",
        },
        Step {
            index: 0x6502,
            sub: 0,
            kind: StepKind::ExpectBits(1 << 8),
            name: "supported drive modes",
            hint: "the drive firmware must offer Cyclic Synchronous Velocity (bit 8)",
        },
    ];
    let v = cfg.max_velocity_rpm;
    let limits = "check the value against the drive's ranges";
    s.extend([
        w(0x6080, 0, SdoData::u32(v), "max motor speed, rpm", limits),
        w(
            0x607F,
            0,
            SdoData::u32(v),
            "max profile velocity, rpm",
            limits,
        ),
        w(
            0x60C5,
            0,
            SdoData::u32(cfg.max_accel_rpm_per_s),
            "max acceleration, rpm/s",
            limits,
        ),
        w(
            0x6085,
            0,
            SdoData::u32(cfg.quick_stop_decel_rpm_per_s),
            "quick stop deceleration, rpm/s",
            limits,
        ),
        w(
            0x605A,
            0,
            SdoData::i16(cfg.quick_stop_option),
            "quick stop option code",
            limits,
        ),
        w(
            0x605E,
            0,
            SdoData::i16(cfg.fault_reaction_option),
            "fault reaction option code",
            limits,
        ),
        w(
            0x6007,
            0,
            SdoData::i16(cfg.abort_connection_option),
            "abort connection option code",
            limits,
        ),
        w(
            0x1029,
            1,
            SdoData::u8(cfg.comm_error_behaviour),
            "error behaviour, communication error",
            limits,
        ),
    ]);
    let host = u32::from(cfg.host_heartbeat_id);
    let consumer = (host << 16) | cfg.consumer_heartbeat_ms.min(0xFFFF);
    let hb = "the drive's heartbeat watchdog guards against a dead host";
    s.extend([
        w(
            0x1016,
            1,
            SdoData::u32(consumer),
            "consumer heartbeat time (host)",
            hb,
        ),
        w(
            0x1017,
            0,
            SdoData::u16(cfg.drive_heartbeat_period_ms.min(0xFFFF) as u16),
            "producer heartbeat time, ms",
            hb,
        ),
        w(
            0x60C2,
            1,
            SdoData::u8(cfg.interpolation_period_ms),
            "interpolation time period value, ms",
            limits,
        ),
        w(
            0x60C2,
            2,
            SdoData::i8(-3),
            "interpolation time index (10^-3 s)",
            limits,
        ),
        w(
            0x6060,
            0,
            SdoData::i8(MODE_CSV),
            "modes of operation",
            "check the drive supports CSV mode",
        ),
        Step {
            index: 0x6061,
            sub: 0,
            kind: StepKind::Expect(MODE_CSV as u8 as u32),
            name: "modes of operation display",
            hint: "the drive did not switch to CSV mode",
        },
    ]);
    remap(
        &mut s,
        0x1400,
        node.rpdo(PdoNum::P1).into(),
        false,
        &RPDO1_MAP,
    );
    remap(
        &mut s,
        0x1800,
        node.tpdo(PdoNum::P1).into(),
        true,
        &TPDO1_MAP,
    );
    if cfg.map_tpdo2 {
        remap(
            &mut s,
            0x1801,
            node.tpdo(PdoNum::P2).into(),
            true,
            &TPDO2_MAP,
        );
    }
    let unused = "unused RPDOs are disabled so that no other sender can command the axis";
    for p in [PdoNum::P2, PdoNum::P3, PdoNum::P4] {
        let cob = INVALID | u32::from(node.rpdo(p));
        s.push(w(
            0x1400 + p.offset(),
            1,
            SdoData::u32(cob),
            "RPDO COB-ID (disable unused)",
            unused,
        ));
    }
    for p in [PdoNum::P3, PdoNum::P4] {
        let cob = INVALID | NO_RTR | u32::from(node.tpdo(p));
        s.push(w(
            0x1800 + p.offset(),
            1,
            SdoData::u32(cob),
            "TPDO COB-ID (disable unused)",
            PDO_HINT,
        ));
    }
    s
}

/// "node 1 refused SDO write 0x6060:00 (modes of operation) = 9 (0x09): abort 0x06090030,
/// value range exceeded; check the drive supports CSV mode".
pub(crate) fn abort_text(node: NodeId, step: &Step, abort: SdoAbortCode) -> String {
    let op = match step.kind {
        StepKind::Write(d) => format!(
            "write 0x{:04X}:{:02X} ({}) = {d}",
            step.index, step.sub, step.name
        ),
        _ => format!("read 0x{:04X}:{:02X} ({})", step.index, step.sub, step.name),
    };
    format!("{node} refused SDO {op}: {abort}; {}", step.hint)
}

/// "node 1 did not answer SDO write 0x6060:00 … within 100 ms; …".
pub(crate) fn timeout_text(
    node: NodeId,
    index: u16,
    sub: u8,
    name: &str,
    timeout_ms: u32,
) -> String {
    format!(
        "{node} did not answer the SDO transfer of 0x{index:04X}:{sub:02X} ({name}) within {timeout_ms} ms; check the bus, the bit rate (1 Mbit/s) and node_id"
    )
}

/// A read-back mismatch.
pub(crate) fn mismatch_text(node: NodeId, step: &Step, got: u32) -> String {
    let want = match step.kind {
        StepKind::Expect(v) => format!("0x{v:08X}"),
        StepKind::ExpectBits(b) => format!("bits 0x{b:08X} set"),
        StepKind::Write(_) => String::new(),
    };
    format!(
        "{node}: 0x{:04X}:{:02X} ({}) reads 0x{got:08X}, expected {want}; {}",
        step.index, step.sub, step.name, step.hint
    )
}
