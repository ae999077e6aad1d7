//! The EPOS4 driver against the simulated EPOS4 on an in-process bus, in virtual time: the
//! drive's position and torque actual (TPDO2) reach the report, and a drive that never sends
//! TPDO2 is named once and reports none. See: #23.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use polyknee_common::canopen::device::DriveDeviceConfig;
use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::canopen::transport::{MemoryBus, MemoryEndpoint};
use polyknee_common::canopen::{CanError, CanFrame, CanTransport};
use polyknee_common::msg::PlantState;
use polyknee_common::sensing::SensingConfig;
use polyknee_drive::backend::{DriveReport, MotorBackend};
use polyknee_drive::epos4::{CanLink, Epos4, TPDO2_MISSING_SYNCS};
use polyknee_drive::sensors::SimSensors;
use polyknee_drive::sim_drive::LoopDrive;

const PERIOD_NS: u64 = 2_000_000;

/// The host's end of the bus; waiting on it lets the drive serve. `drop_tpdo2`: the host
/// never sees the drive's TPDO2 (0x281), as with a drive that does not send it.
struct Link {
    bus: MemoryEndpoint,
    drive: Rc<RefCell<LoopDrive>>,
    drop_tpdo2: bool,
}

impl CanTransport for Link {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.bus.send(frame)
    }
    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        loop {
            match self.bus.recv()? {
                Some(f) if self.drop_tpdo2 && f.id() == 0x281 => continue,
                other => return Ok(other),
            }
        }
    }
}

impl CanLink for Link {
    fn wait(&self, _timeout: Duration) {
        self.drive.borrow_mut().serve();
    }
}

struct Rig {
    host: Epos4<Link>,
    drive: Rc<RefCell<LoopDrive>>,
    sensors: SimSensors,
}

/// The host's settings: the drive's RPDO timeout off (its clock is the wall clock until the
/// first period; a loaded test machine must not trip it during start-up).
fn host_cfg(map_tpdo2: bool) -> DriveHostConfig {
    DriveHostConfig {
        interpolation_period_ms: 0,
        map_tpdo2,
        ..DriveHostConfig::default()
    }
}

fn rig(cfg: &DriveHostConfig, sensing: &SensingConfig, drop_tpdo2: bool) -> Rig {
    let bus = MemoryBus::new();
    let drive = LoopDrive::new(&DriveDeviceConfig::default(), bus.endpoint()).expect("drive");
    let drive = Rc::new(RefCell::new(drive));
    drive.borrow_mut().serve();
    let link = Link {
        bus: bus.endpoint(),
        drive: drive.clone(),
        drop_tpdo2,
    };
    let host =
        Epos4::connect(cfg, sensing, link, PERIOD_NS, Duration::from_secs(10)).expect("enabled");
    Rig {
        host,
        drive,
        sensors: SimSensors::new(sensing, 1),
    }
}

fn plant(tick: u64, turns: f64, torque_mnm: f64) -> PlantState {
    let mut p = PlantState {
        motor_turns: turns,
        motor_torque_mnm: torque_mnm,
        ..PlantState::default()
    };
    p.header.tick = tick;
    p
}

impl Rig {
    /// One lockstep period at `tick`: the drive shown `state` first (as plant-sim does), then
    /// the command applied and the answer to its SYNC waited for.
    fn lockstep_period(&mut self, t0_ns: u64, tick: u64, mut state: PlantState) -> DriveReport {
        let now = t0_ns + tick * PERIOD_NS;
        self.drive.borrow_mut().set_virtual_time(now);
        self.drive
            .borrow_mut()
            .show_plant(&self.sensors, &mut state);
        if let Some(r) = self.host.apply(now, 0.0, true, 0.002) {
            return r;
        }
        for _ in 0..1000 {
            self.host.wait_link(Duration::ZERO);
            if let Some(r) = self.host.poll_answer() {
                return r;
            }
        }
        panic!("no answer to the SYNC of tick {tick}");
    }
}

#[test]
fn position_and_torque_of_the_period_start_arrive_with_tpdo2_and_wrap_as_int32() {
    let sensing = SensingConfig {
        sim_start_inc: i64::from(i32::MAX) - 3000,
        sim_torque_noise_mnm: 0.0,
        ..SensingConfig::default()
    };
    let mut r = rig(&host_cfg(true), &sensing, false);
    r.host.set_lockstep(true);
    let t0 = r.drive.borrow().now_ns();
    let mut last = None;
    for k in 0..10u64 {
        // a quarter turn per period: 512 increments; 19 mN·m = 200 ‰ of 95 mN·m
        let turns = 0.25 * k as f64;
        let torque = 19.0 - k as f64 * 0.95;
        let rep = r.lockstep_period(t0, k, plant(k, turns, torque));
        let want = (i64::from(i32::MAX) - 3000 + 512 * k as i64) as i32; // wraps past k = 5
        let pos = rep.position_inc.expect("position after TPDO2");
        assert_eq!(pos, want, "tick {k}");
        assert_eq!(pos, sensing.sim_position_inc(turns));
        let t = rep.torque_mnm.expect("torque after TPDO2");
        assert!((t - torque).abs() < 1e-9, "tick {k}: {t} vs {torque} mN·m");
        if let Some(prev) = last {
            assert_eq!(pos.wrapping_sub(prev), 512, "tick {k}");
        }
        last = Some(pos);
    }
    assert!(
        last.is_some_and(|p| p < 0),
        "wrapped past i32::MAX: {last:?}"
    );
    assert!(r.host.faults.is_empty(), "{:?}", r.host.faults);
}

#[test]
fn a_drive_without_tpdo2_is_named_once_and_reports_no_position() {
    let mut r = rig(&host_cfg(true), &SensingConfig::default(), true);
    // real time: each period's TPDOs come during it
    let mut now = r.drive.borrow().now_ns();
    for k in 0..(TPDO2_MISSING_SYNCS + 20) {
        now += PERIOD_NS;
        let rep = r
            .host
            .apply(now, 0.0, true, 0.002)
            .expect("real time answers at once");
        assert_eq!(
            (rep.position_inc, rep.torque_mnm),
            (None, None),
            "period {k}"
        );
        r.host.wait_link(Duration::ZERO);
    }
    let named: Vec<&String> = r
        .host
        .faults
        .iter()
        .filter(|f| f.contains("TPDO2"))
        .collect();
    assert_eq!(named.len(), 1, "once: {:?}", r.host.faults);
    for part in [
        "COB-ID 0x281",
        "0x1A01",
        "0x6064",
        "sensing = 0",
        "drive.map_tpdo2 = false",
    ] {
        assert!(named[0].contains(part), "{part} in {}", named[0]);
    }
}

#[test]
fn a_drive_whose_tpdo2_is_not_mapped_reports_no_position_and_no_error() {
    let mut r = rig(&host_cfg(false), &SensingConfig::default(), false);
    r.host.set_lockstep(true);
    let t0 = r.drive.borrow().now_ns();
    for k in 0..(TPDO2_MISSING_SYNCS + 5) {
        let rep = r.lockstep_period(t0, k, plant(k, 1.0, 10.0));
        assert_eq!((rep.position_inc, rep.torque_mnm), (None, None), "tick {k}");
    }
    assert!(r.host.faults.is_empty(), "{:?}", r.host.faults);
}
