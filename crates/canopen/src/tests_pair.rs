//! A `DriveHost` and a `DriveDevice` on a `MemoryBus` in virtual time (quinn-proto's `Pair`):
//! the host's control loop ticks every period, both sides' timers fire when due, frames are
//! delivered at once, and the foundation's motor model (`hydraulics::MotorModel`) closes the
//! loop on the device side. Each test reads as a story.

use super::Cia402State;
use super::device::{DeviceEvent, DriveDevice, DriveDeviceConfig};
use super::emcy::Emcy;
use super::frame::CanFrame;
use super::host::{DriveEvent, DriveHost, HostPhase};
use super::host_config::DriveHostConfig;
use super::nmt::NmtState;
use super::transport::{CanTransport, MemoryBus, MemoryEndpoint};
use polyknee_models::hydraulics::{MotorConfig, MotorModel};

pub(super) const MS: u64 = 1_000_000;

pub(super) struct Pair {
    pub now_ns: u64,
    pub period_ns: u64,
    next_cycle_ns: u64,
    pub host: DriveHost,
    pub dev: DriveDevice,
    _bus: MemoryBus,
    host_ep: MemoryEndpoint,
    dev_ep: MemoryEndpoint,
    tap: MemoryEndpoint,
    /// false: the host process is dead (no calls at all).
    pub host_alive: bool,
    /// false: the drive is unplugged (its frames are lost).
    pub dev_connected: bool,
    /// Replaces a frame from the drive before the host sees it (fault injection).
    pub tamper: Option<fn(&CanFrame) -> Option<CanFrame>>,
    motor: MotorModel,
    /// Every frame on the bus with its time.
    pub log: Vec<(u64, CanFrame)>,
    pub host_events: Vec<(u64, DriveEvent)>,
    pub dev_events: Vec<(u64, DeviceEvent)>,
}

impl Pair {
    pub fn new(host_cfg: &DriveHostConfig) -> Self {
        let period_ms = u64::from(host_cfg.interpolation_period_ms.max(2));
        Self::with_period(host_cfg, period_ms * MS)
    }

    pub fn with_period(host_cfg: &DriveHostConfig, period_ns: u64) -> Self {
        let bus = MemoryBus::new();
        let mut dev = DriveDevice::new(&DriveDeviceConfig::default()).unwrap();
        dev.power_on(0);
        let mut p = Self {
            now_ns: 0,
            period_ns,
            next_cycle_ns: 0,
            host: DriveHost::new(host_cfg).unwrap(),
            dev,
            host_ep: bus.endpoint(),
            dev_ep: bus.endpoint(),
            tap: bus.endpoint(),
            _bus: bus,
            host_alive: true,
            dev_connected: true,
            tamper: None,
            motor: MotorModel::new(&MotorConfig::default()),
            log: Vec::new(),
            host_events: Vec::new(),
            dev_events: Vec::new(),
        };
        p.deliver();
        p
    }

    /// A pair whose host has started and reached Running.
    pub fn enabled(host_cfg: &DriveHostConfig) -> Self {
        let mut p = Self::new(host_cfg);
        p.host.start(0).unwrap();
        p.run_until_event(2000 * MS, |e| *e == DriveEvent::Enabled);
        assert_eq!(p.host.phase(), HostPhase::Running);
        p
    }

    /// A new host process in place of the old one (which is dead or done): frames queued for
    /// the old one are lost with its socket.
    pub fn replace_host(&mut self, host_cfg: &DriveHostConfig) {
        while let Ok(Some(_)) = self.host_ep.recv() {}
        self.host = DriveHost::new(host_cfg).unwrap();
        self.host_alive = true;
    }

    /// Moves frames until both sides are quiet.
    fn deliver(&mut self) {
        let now = self.now_ns;
        for _ in 0..10_000 {
            let mut moved = false;
            if self.host_alive {
                while let Some(f) = self.host.poll_transmit() {
                    self.host_ep.send(&f).unwrap();
                    moved = true;
                }
            }
            while let Some(f) = self.dev.poll_transmit() {
                let f = match self.tamper {
                    Some(t) => t(&f),
                    None => Some(f),
                };
                if let (true, Some(f)) = (self.dev_connected, f) {
                    self.dev_ep.send(&f).unwrap();
                }
                moved = true;
            }
            while let Some(f) = self.tap.recv().unwrap() {
                self.log.push((now, f));
            }
            while let Some(f) = self.dev_ep.recv().unwrap() {
                self.dev.handle_frame(now, &f);
                moved = true;
            }
            if self.host_alive {
                while let Some(f) = self.host_ep.recv().unwrap() {
                    self.host.handle_frame(now, &f);
                    moved = true;
                }
            }
            while let Some(e) = self.dev.poll_event() {
                self.dev_events.push((now, e));
            }
            if self.host_alive {
                while let Some(e) = self.host.poll_event() {
                    self.host_events.push((now, e));
                }
            }
            if !moved {
                return;
            }
        }
        panic!("frames ping-pong forever at t = {now} ns");
    }

    /// Runs the event loop until `end_ns` (virtual time).
    pub fn run_until(&mut self, end_ns: u64) {
        while self.now_ns < end_ns {
            let mut next = end_ns.min(self.now_ns + MS); // motor model resolution
            if self.host_alive {
                next = next.min(self.next_cycle_ns.max(self.now_ns));
                if let Some(t) = self.host.poll_timeout() {
                    next = next.min(t.max(self.now_ns));
                }
            }
            if let Some(t) = self.dev.poll_timeout() {
                next = next.min(t.max(self.now_ns));
            }
            if next > self.now_ns {
                let cmd = self.dev.velocity_command_rpm(self.now_ns);
                self.motor
                    .advance(cmd, (next - self.now_ns) as f64 * 1e-9, 1e-4);
                self.dev.set_actual_velocity_rpm(self.motor.speed_rpm());
            }
            self.now_ns = next;
            if self.host_alive {
                self.host.handle_timeout(next);
                if self.next_cycle_ns <= next {
                    self.host.cycle(next);
                    self.next_cycle_ns = next + self.period_ns;
                }
            }
            self.dev.handle_timeout(next);
            self.deliver();
        }
    }

    pub fn run_ms(&mut self, ms: u64) {
        let end = self.now_ns + ms * MS;
        self.run_until(end);
    }

    /// Runs until the host reports an event matching `pred` (at most `limit_ns` more).
    pub fn run_until_event(&mut self, limit_ns: u64, pred: impl Fn(&DriveEvent) -> bool) -> u64 {
        let end = self.now_ns + limit_ns;
        let seen = self.host_events.len();
        while self.now_ns < end {
            let step = (self.now_ns + self.period_ns).min(end);
            self.run_until(step);
            if let Some((t, _)) = self.host_events[seen..].iter().find(|(_, e)| pred(e)) {
                return *t;
            }
        }
        panic!(
            "no matching host event within {limit_ns} ns; events: {:?}",
            self.host_events
        );
    }

    pub fn emcys(&self) -> Vec<(u64, u16)> {
        self.log
            .iter()
            .filter_map(|(t, f)| Emcy::parse(f).ok().map(|e| (*t, e.error_code)))
            .collect()
    }
}

#[test]
fn startup_script_reaches_operation_enabled_in_csv() {
    let mut p = Pair::new(&DriveHostConfig::default());
    p.host.start(0).unwrap();
    let t = p.run_until_event(2000 * MS, |e| *e == DriveEvent::Enabled);
    assert!(t < 200 * MS, "enabled after {} ms", t / MS);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
    assert_eq!(p.dev.mode_of_operation(), 9);
    assert_eq!(p.dev.nmt_state(), NmtState::Operational);
    let od = |i, s| p.dev.read_object(i, s).unwrap();
    assert_eq!(od(0x1016, 1), 0x007F_0064); // watching host 0x7F, 100 ms
    assert_eq!(od(0x1017, 0), 20);
    assert_eq!(od(0x6080, 0), 5000);
    assert_eq!(od(0x6007, 0), 3);
    assert_eq!(od(0x60C2, 1), 2);
    assert_eq!(od(0x1600, 0), 2);
    for i in [0x1401, 0x1402, 0x1403] {
        assert_ne!(
            od(i, 1) & 0x8000_0000,
            0,
            "RPDO at 0x{i:04X} must be disabled"
        );
    }
    // order on the bus: host heartbeat before NMT start, NMT start before the first RPDO1
    let pos = |want: &str| {
        p.log
            .iter()
            .position(|(_, f)| f.to_string() == want)
            .unwrap()
    };
    assert!(pos("77F#05") < pos("000#0101"));
    assert!(pos("000#0101") < p.log.iter().position(|(_, f)| f.id() == 0x201).unwrap());
    let events: Vec<&DriveEvent> = p.host_events.iter().map(|(_, e)| e).collect();
    assert_eq!(events, [&DriveEvent::Configured, &DriveEvent::Enabled]);
}

#[test]
fn velocity_commands_follow_and_are_clamped() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    assert_eq!(p.host.set_target_rpm(1000.0), 1000);
    p.run_ms(300);
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 1000.0);
    let s = p.host.status();
    assert!(
        (s.velocity_rpm - 1000).abs() <= 5,
        "actual {} rpm",
        s.velocity_rpm
    );
    assert_eq!(s.state, Some(Cia402State::OperationEnabled));
    p.host.set_target_rpm(-2500.4);
    p.dev.set_warning(true); // statusword bit 7 must not disturb the host's decoding
    p.run_ms(300);
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), -2500.0);
    assert!((p.host.status().velocity_rpm + 2500).abs() <= 10);
    assert_eq!(p.host.phase(), HostPhase::Running);
    assert_eq!(p.host.set_target_rpm(9000.0), 5000);
    assert_eq!(p.host.set_target_rpm(f64::NAN), 0);
}

#[test]
fn each_cycle_is_rpdo1_sync_tpdo1_tpdo2() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.host.set_target_rpm(500.0);
    let from = p.log.len();
    p.run_ms(100);
    let ids: Vec<u16> = p.log[from..]
        .iter()
        .map(|(_, f)| f.id())
        .filter(|&id| id < 0x700)
        .collect();
    assert_eq!(ids.len() % 4, 0);
    for c in ids.chunks(4) {
        assert_eq!(c, [0x201, 0x080, 0x181, 0x281]);
    }
    assert_eq!(ids.len() / 4, 50); // 100 ms at 500 Hz
}
