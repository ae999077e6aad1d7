//! CAN targets: the EPOS4 host ([`can_host`]), the simulated drive ([`can_device`]) and
//! cannelloni datagrams ([`cannelloni`]).
//!
//! [`can_host`] and [`can_device`] run a `DriveHost` and a `DriveDevice` (node 1, default
//! configurations) on an honest in-memory bus in virtual time, as `tests_pair.rs` does, and
//! let the fuzzer interleave control periods, timeouts between frames, target changes, API
//! calls, dropped and corrupted frames, drive faults, and frames of its own (biased towards
//! node 1's identifiers). The frame shapes the protocol allows are written down here from the
//! notes (§3, §5), independently of the decoders, so a decoder that accepts too much is caught.

use std::sync::OnceLock;

use polyknee_canopen::cannelloni as cnl;
use polyknee_canopen::pdo::Rpdo1;
use polyknee_canopen::{
    CanFrame, Cia402State, Controlword, DriveDevice, DriveDeviceConfig, DriveHost, DriveHostConfig,
    HostPhase, NodeId,
};

use crate::input::Input;

const MS: u64 = 1_000_000;
/// At most this many control periods per input (keeps one execution short).
const MAX_PERIODS: u32 = 3000;
/// Identifiers node 1 and its host use, picked by a byte below 0xC0.
const IDS: [u16; 13] = [
    0x000, 0x080, 0x081, 0x181, 0x201, 0x281, 0x301, 0x401, 0x501, 0x581, 0x601, 0x701, 0x77F,
];

/// A frame the host may act on: the shapes of the drive's frames (CiA 301):
/// SDO response 581#8 bytes, EMCY 081#8, TPDO1 181#6, TPDO2 281#8, heartbeat 701#ss with a
/// known NMT state. Anything else must leave the host exactly as it was.
pub fn host_may_act_on(f: &CanFrame) -> bool {
    match (f.id(), f.len()) {
        (0x581, 8) | (0x081, 8) | (0x181, 6) | (0x281, 8) => true,
        (0x701, 1) => matches!(f.data()[0], 0x00 | 0x04 | 0x05 | 0x7F),
        _ => false,
    }
}

/// Length of RPDO `k` (0..4) of `dev` as mapped now, and its COB-ID if the PDO is valid.
fn rpdo_shape(dev: &DriveDevice, k: u16) -> Option<(u16, u8)> {
    let cob = dev.read_object(0x1400 + k, 1).ok()?;
    if cob & 0x8000_0000 != 0 {
        return None;
    }
    let n = dev.read_object(0x1600 + k, 0).ok()?;
    let mut bits = 0u32;
    for sub in 1..=n.min(8) {
        bits += dev.read_object(0x1600 + k, sub as u8).ok()? & 0xFF;
    }
    Some(((cob & 0x7FF) as u16, (bits / 8) as u8))
}

/// A frame the simulated drive may act on: NMT 000#cs nn, SYNC 080# (or with a counter byte),
/// an SDO request 601#8 bytes, any heartbeat 7xx#ss (its consumer), or a valid RPDO with the
/// length its current mapping gives. Anything else must not enable the drive, change its
/// target or controlword, nor raise the speed it commands.
pub fn device_may_act_on(dev: &DriveDevice, f: &CanFrame) -> bool {
    let rpdo = (0..4).any(|k| rpdo_shape(dev, k) == Some((f.id(), f.len())));
    rpdo || matches!(
        (f.id(), f.len()),
        (0x000, 2) | (0x080, 0) | (0x080, 1) | (0x601, 8)
    ) || (0x701..=0x77F).contains(&f.id()) && f.len() == 1
}

/// Where the fuzzer's own frames go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Host,
    Device,
}

/// Host and drive on an honest bus, with the checks of every invariant.
#[derive(Clone)]
struct Pair {
    host: DriveHost,
    dev: DriveDevice,
    node: NodeId,
    max_rpm: i32,
    now: u64,
    period: u64,
    periods: u32,
    /// What `set_target_rpm` last returned: the only non-zero target the host may send.
    commanded: i32,
    /// The next frames from the drive to drop.
    drop_next: u8,
    /// Corrupt the next frame from the drive: (mode, position).
    corrupt_next: Option<(u8, u8)>,
}

impl Pair {
    fn new(start: bool) -> Self {
        let cfg = DriveHostConfig::default();
        let host = DriveHost::new(&cfg).expect("default host config is valid");
        let mut dev =
            DriveDevice::new(&DriveDeviceConfig::default()).expect("default drive is valid");
        dev.power_on(0);
        let mut p = Self {
            node: NodeId::new(cfg.node_id).expect("default node id"),
            max_rpm: cfg.max_velocity_rpm as i32,
            host,
            dev,
            now: 0,
            period: u64::from(cfg.interpolation_period_ms.max(1)) * MS,
            periods: 0,
            commanded: 0,
            drop_next: 0,
            corrupt_next: None,
        };
        // the power-on boot-up reaches an idle host, as on a real bus before the service starts
        p.pump();
        if start {
            p.host.start(0).expect("a new host starts");
            p.pump();
        }
        p
    }

    /// Checks a frame the host sent: only its identifiers; RPDO1 carries target 0 or the
    /// commanded target with controlword Enable operation, never beyond the limit.
    fn check_host_tx(&self, f: &CanFrame) {
        assert!(
            matches!(f.id(), 0x000 | 0x080 | 0x201 | 0x601 | 0x77F),
            "invariant `host sends only NMT, SYNC, RPDO1, SDO and its heartbeat`: {f}"
        );
        if let Ok(r) = Rpdo1::parse(f, self.node) {
            let t = r.target_velocity_rpm;
            assert!(
                t.abs() <= self.max_rpm,
                "invariant `target within max_velocity_rpm`: {t} rpm in {f}"
            );
            assert!(
                t == 0 || (t == self.commanded && r.controlword == Controlword::ENABLE_OPERATION),
                "invariant `host commands only the set target, and only while enabled`: {f} (commanded {} rpm)",
                self.commanded
            );
        }
    }

    /// Delivers `f` to the host; a frame of no allowed shape must change nothing at all.
    fn send_host(&mut self, f: &CanFrame) {
        if host_may_act_on(f) {
            self.host.handle_frame(self.now, f);
            return;
        }
        let mut idle = self.host.clone();
        idle.handle_timeout(self.now);
        let before = self.host.phase();
        self.host.handle_frame(self.now, f);
        assert_eq!(
            format!("{idle:?}"),
            format!("{:?}", self.host),
            "invariant `a malformed frame changes nothing in the host`: {f} (phase {before:?})"
        );
    }

    /// Delivers `f` to the drive; a frame of no allowed shape must not enable it, change its
    /// target or controlword, or raise the speed it commands.
    fn send_device(&mut self, f: &CanFrame) {
        if device_may_act_on(&self.dev, f) {
            self.dev.handle_frame(self.now, f);
            return;
        }
        let mut idle = self.dev.clone();
        idle.handle_timeout(self.now);
        self.dev.handle_frame(self.now, f);
        let (a, b) = (&idle, &self.dev);
        if a.state() != Cia402State::OperationEnabled {
            assert_ne!(
                b.state(),
                Cia402State::OperationEnabled,
                "invariant `a malformed frame never enables the drive`: {f}"
            );
        }
        for (index, name) in [
            (0x60FF, "target velocity"),
            (0x6040, "controlword"),
            (0x6060, "mode"),
        ] {
            assert_eq!(
                a.read_object(index, 0),
                b.read_object(index, 0),
                "invariant `a malformed frame never changes the drive's {name}`: {f}"
            );
        }
        let (ca, cb) = (
            a.velocity_command_rpm(self.now),
            b.velocity_command_rpm(self.now),
        );
        assert!(
            cb.abs() <= ca.abs() && ca * cb >= 0.0,
            "invariant `a malformed frame never raises the commanded speed`: {f}: {ca} → {cb} rpm"
        );
    }

    /// Moves frames until both sides are quiet.
    fn pump(&mut self) {
        for _ in 0..10_000 {
            let mut moved = false;
            while let Some(f) = self.host.poll_transmit() {
                self.check_host_tx(&f);
                self.send_device(&f);
                moved = true;
            }
            while let Some(f) = self.dev.poll_transmit() {
                moved = true;
                if self.drop_next > 0 {
                    self.drop_next -= 1;
                    continue;
                }
                let f = match self.corrupt_next.take() {
                    Some((mode, at)) => corrupt(&f, mode, at),
                    None => f,
                };
                self.send_host(&f);
            }
            while let Some(e) = self.host.poll_event() {
                if std::env::var_os("POLYKNEE_FUZZ_TRACE").is_some() {
                    eprintln!("{} ns: {e:?}", self.now);
                }
            }
            while self.dev.poll_event().is_some() {}
            if !moved {
                return;
            }
        }
        panic!(
            "invariant `the bus goes quiet`: frames ping-pong forever at {} ns",
            self.now
        );
    }

    /// Advances the time by `dt` ns, running both sides' timers but no control period.
    fn wait(&mut self, dt: u64) {
        self.now = self.now.saturating_add(dt);
        self.host.handle_timeout(self.now);
        self.dev.handle_timeout(self.now);
        self.pump();
    }

    /// `n` control periods: timers, `cycle`, the drive's ideal motor follows its command.
    fn run(&mut self, n: u32) {
        for _ in 0..n {
            if self.periods >= MAX_PERIODS {
                return;
            }
            self.periods += 1;
            self.now += self.period;
            let cmd = self.dev.velocity_command_rpm(self.now);
            self.dev.set_actual_velocity_rpm(cmd);
            self.host.handle_timeout(self.now);
            self.host.cycle(self.now);
            self.dev.handle_timeout(self.now);
            self.pump();
        }
    }

    fn call(&mut self, which: u8) {
        let now = self.now;
        // a call refused in this phase has no effect: nothing to check
        let _ = match which % 4 {
            0 => self.host.start(now),
            1 => self.host.quick_stop(now),
            2 => self.host.fault_reset(now),
            _ => self.host.shutdown(now),
        };
        self.pump();
    }

    /// A pair whose host reached Running and streams 1000 rpm (built once, then cloned).
    fn enabled() -> Self {
        static SNAP: OnceLock<Pair> = OnceLock::new();
        SNAP.get_or_init(|| {
            let mut p = Pair::new(true);
            for _ in 0..1000 {
                if p.host.phase() == HostPhase::Running {
                    break;
                }
                p.run(1);
            }
            assert_eq!(
                p.host.phase(),
                HostPhase::Running,
                "the honest pair enables"
            );
            p.commanded = p.host.set_target_rpm(1000.0);
            p.run(5);
            p.periods = 0;
            p
        })
        .clone()
    }
}

/// `f` with one bit of its data or identifier flipped, or another length.
fn corrupt(f: &CanFrame, mode: u8, at: u8) -> CanFrame {
    let mut data = f.raw_data();
    let (mut id, mut len) = (f.id(), usize::from(f.len()));
    match mode % 3 {
        0 => data[usize::from(at / 8) % 8] ^= 1 << (at % 8),
        1 => len = usize::from(at % 9),
        _ => id ^= 1 << (at % 11),
    }
    CanFrame::new(id & 0x7FF, &data[..len]).unwrap_or(*f)
}

/// A frame from the fuzzer: an identifier of node 1 (byte < 0xC0) or any, 0–8 bytes.
fn frame(inp: &mut Input<'_>) -> CanFrame {
    let pick = inp.u8();
    let id = if pick < 0xC0 {
        IDS[usize::from(pick) % IDS.len()]
    } else {
        inp.u16() & 0x7FF
    };
    let len = usize::from(inp.u8() % 9);
    let mut data = [0u8; 8];
    let got = inp.bytes(len);
    data[..got.len()].copy_from_slice(got);
    CanFrame::new(id, &data[..len]).unwrap_or_else(|_| unreachable!("id masked, len ≤ 8"))
}

fn drive(data: &[u8], side: Side) {
    let mut inp = Input::new(data);
    let mode = inp.u8();
    let mut p = match mode % 3 {
        0 => Pair::enabled(),
        1 => Pair::new(true),
        _ => Pair::new(false),
    };
    while !inp.is_empty() {
        match inp.u8() % 8 {
            0 => p.run(1 + u32::from(inp.u8() % 16)),
            1 => {
                let f = frame(&mut inp);
                match side {
                    Side::Host => p.send_host(&f),
                    Side::Device => p.send_device(&f),
                }
                p.pump();
            }
            // timeouts between frames: 0 … 655 ms
            2 => p.wait(u64::from(inp.u16()) * 10_000),
            3 => {
                let raw = inp.u16() as i16;
                let rpm = if raw == i16::MIN {
                    f64::NAN
                } else {
                    f64::from(raw) * 0.5
                };
                p.commanded = p.host.set_target_rpm(rpm);
            }
            4 => p.call(inp.u8()),
            5 => p.corrupt_next = Some((inp.u8(), inp.u8())),
            6 => p.drop_next = inp.u8() % 8,
            _ => {
                const CODES: [u16; 6] = [0x8130, 0x8120, 0x8250, 0x2310, 0x3210, 0xFF01];
                let b = inp.u8();
                let code = CODES
                    .get(usize::from(b))
                    .copied()
                    .unwrap_or(u16::from(b) << 8);
                p.dev.inject_fault(p.now, code);
                p.pump();
            }
        }
    }
}

/// Target `can_host`: `DriveHost::handle_frame` sequences with timeouts between them, the
/// drive honest except for the fuzzer's own, dropped and corrupted frames.
///
/// Invariants: a frame of no allowed shape leaves the host exactly as it was (so it never
/// enables the drive nor changes the commanded speed); the host sends only its identifiers,
/// and RPDO1 carries 0 rpm or the commanded target (with Enable operation), within
/// `max_velocity_rpm`; the bus goes quiet after each step.
pub fn can_host(data: &[u8]) {
    drive(data, Side::Host);
}

/// Target `can_device`: the simulated EPOS4 fed the fuzzer's frames between an honest host's.
///
/// Invariants: a frame of no allowed shape never enables the drive, never changes its target
/// velocity, controlword or mode, never raises the speed it commands; the host's invariants
/// of [`can_host`] hold throughout.
pub fn can_device(data: &[u8]) {
    drive(data, Side::Device);
}

/// Target `cannelloni`: one datagram through `cannelloni::decode`.
///
/// Invariants: decode is total; an accepted datagram holds 11-bit data frames of ≤ 8 bytes;
/// one with no skipped frame re-encodes to the same bytes; its frames, delivered to an
/// enabled host and to the drive, keep the invariants of [`can_host`] and [`can_device`].
pub fn cannelloni(data: &[u8]) {
    let Ok(dg) = cnl::decode(data) else {
        return;
    };
    for f in &dg.frames {
        assert!(
            f.id() <= 0x7FF && f.len() <= 8,
            "invariant `decoded frames are 11-bit, ≤ 8 bytes`: {f}"
        );
    }
    if dg.skipped == 0 {
        let mut out = Vec::new();
        cnl::encode(dg.seq, &dg.frames, &mut out);
        assert_eq!(
            out, data,
            "invariant `decode then encode gives the same datagram`"
        );
    }
    let mut p = Pair::enabled();
    for f in &dg.frames {
        p.send_host(f);
        p.send_device(f);
        p.pump();
        p.run(1);
    }
}
