//! The simulated EPOS4 node: [`DriveDevice`] (the sans-IO CANopen device of
//! `polyknee_common::canopen`) served on the cannelloni link by a thread of its own, so that it
//! answers SDOs, heartbeats, RPDOs and SYNCs as they arrive. Its clock is the wall clock until
//! [`SimDrive::set_virtual_time`] is first called (lockstep), then the plant's simulated time.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use polyknee_common::canopen::cannelloni::CannelloniConfig;
use polyknee_common::canopen::device::{DeviceEvent, DriveDevice, DriveDeviceConfig};
use polyknee_common::canopen::transport::MemoryEndpoint;
use polyknee_common::canopen::{CanError, CanTransport, Cia402State};
use polyknee_common::msg::{PlantState, sim_drive};
use polyknee_runtime::clock::now_ns;
use polyknee_transport::cannelloni::UdpCannelloni;

use crate::sensors::SimSensors;

/// Why the simulated drive did not start.
#[derive(Debug, thiserror::Error)]
pub enum SimDriveError {
    /// Its end of the cannelloni link cannot be opened.
    #[error("simulated EPOS4: cannelloni link {addr}: {source}")]
    Link {
        /// The address it binds.
        addr: String,
        /// Why.
        source: CanError,
    },
    /// `[sim_drive]` is invalid.
    #[error("sim_drive: {0}")]
    Config(#[from] polyknee_common::validate::ConfigError),
    /// Its serving thread did not start.
    #[error("simulated EPOS4: cannot start its thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// The simulated drive and its serving thread; stops and joins on drop.
pub struct SimDrive {
    device: Arc<Mutex<DriveDevice>>,
    virtual_ns: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn lock(d: &Mutex<DriveDevice>) -> MutexGuard<'_, DriveDevice> {
    d.lock().unwrap_or_else(|p| p.into_inner())
}

impl SimDrive {
    /// Powers the drive on and serves it on `link` (the motor service's link, reversed).
    ///
    /// With `lockstep`, the drive's watches (RPDO timeout 0x8250, heartbeat consumers) run on
    /// simulated time only: until the run's clock starts ([`Self::set_virtual_time`]) they are
    /// held at the current time, so a host that a busy machine deschedules for a few periods
    /// while the graph starts is not taken for a dead one (a lockstep run models no wall-time
    /// faults; a real-time run keeps the drive's real timing).
    pub fn spawn(
        cfg: &DriveDeviceConfig,
        motor_side: &CannelloniConfig,
        lockstep: bool,
    ) -> Result<Self, SimDriveError> {
        let link = CannelloniConfig {
            bind_addr: motor_side.peer_addr.clone(),
            peer_addr: motor_side.bind_addr.clone(),
        };
        let mut bus = UdpCannelloni::open(&link).map_err(|source| SimDriveError::Link {
            addr: link.bind_addr.clone(),
            source,
        })?;
        let mut dev = DriveDevice::new(cfg)?;
        dev.power_on(now_ns());
        let device = Arc::new(Mutex::new(dev));
        let virtual_ns = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, v, s) = (device.clone(), virtual_ns.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("sim-epos4".into())
            .spawn(move || {
                while !s.load(Ordering::Relaxed) {
                    bus.wait_readable(Duration::from_millis(1));
                    let vt = v.load(Ordering::Acquire);
                    let now = if vt == 0 { now_ns() } else { vt };
                    serve(&mut lock(&d), &mut bus, now, lockstep && vt == 0);
                }
            })
            .map_err(SimDriveError::Thread)?;
        Ok(Self {
            device,
            virtual_ns,
            stop,
            thread: Some(thread),
        })
    }

    /// From now on the drive's clock is `now_ns` (simulated time); never decreases.
    /// The first call switches the drive from wall time to simulated time: its RPDO and
    /// heartbeat watches restart at `now_ns` ([`DriveDevice::rebase_clock`]), so the time the
    /// graph took to start (wall) is not taken for a silent host (EMCY 0x8250) on a busy machine.
    pub fn set_virtual_time(&self, now_ns: u64) {
        let now_ns = now_ns.max(1);
        let mut dev = lock(&self.device);
        if self.virtual_ns.fetch_max(now_ns, Ordering::AcqRel) == 0 {
            dev.rebase_clock(now_ns);
        }
    }

    /// The drive's clock now, ns.
    pub fn now_ns(&self) -> u64 {
        match self.virtual_ns.load(Ordering::Acquire) {
            0 => now_ns(),
            v => v,
        }
    }

    /// The motor speed the drive commands now (its velocity loop's set point, or the quick-stop
    /// ramp), rpm.
    pub fn velocity_command_rpm(&self) -> f64 {
        let now = self.now_ns();
        lock(&self.device).velocity_command_rpm(now)
    }

    /// Tells the drive the motor's actual speed (reported in its TPDO), rpm.
    pub fn set_actual_velocity_rpm(&self, v: f64) {
        lock(&self.device).set_actual_velocity_rpm(v);
    }

    /// The drive's state as a [`sim_drive`] code.
    pub fn state_code(&self) -> u32 {
        state_code(&lock(&self.device))
    }

    /// Shows the drive the plant state about to be published ([`show_plant`]); its state
    /// code.
    pub fn show_plant(&self, sensors: &SimSensors, state: &mut PlantState) -> u32 {
        show_plant(&mut lock(&self.device), sensors, state)
    }
}

/// What a simulated drive reports of `state` from its next SYNC on: the motor's speed (0x606C),
/// its position and torque actual (0x6064, 0x6077) as `sensors` read them, the same numbers
/// the model-level motor reports; records the drive's [`sim_drive`] code in `state` and
/// returns it.
pub fn show_plant(dev: &mut DriveDevice, sensors: &SimSensors, state: &mut PlantState) -> u32 {
    dev.set_actual_velocity_rpm(state.motor_rpm);
    let r = sensors.read(state);
    dev.set_actual_position_inc(r.position_inc);
    dev.set_actual_torque_permille(r.torque_permille);
    let code = state_code(dev);
    state.drive_state = code;
    code
}

/// One pass of a simulated drive on `bus` at `now_ns`: every frame that arrived, the drive's
/// timers, what it sends, its events logged. `hold_watches`: the run's clock has not started
/// (lockstep), so the drive's watches are held at `now_ns`.
pub fn serve<T: CanTransport>(dev: &mut DriveDevice, bus: &mut T, now_ns: u64, hold_watches: bool) {
    loop {
        match bus.recv() {
            Ok(Some(f)) => dev.handle_frame(now_ns, &f),
            Ok(None) => break,
            Err(e) => {
                tracing::warn!("simulated EPOS4: {e}");
                break;
            }
        }
    }
    if hold_watches {
        dev.rebase_clock(now_ns);
    }
    dev.handle_timeout(now_ns);
    while let Some(f) = dev.poll_transmit() {
        if let Err(e) = bus.send(&f) {
            tracing::debug!("simulated EPOS4: send: {e}");
        }
    }
    while let Some(ev) = dev.poll_event() {
        match ev {
            // at warn, in hex: tests and people read the code from the log
            DeviceEvent::Emcy { code } => tracing::warn!(
                "simulated EPOS4: EMCY 0x{code:04X}: {}",
                polyknee_common::canopen::emcy::describe(code)
            ),
            other => tracing::info!("simulated EPOS4: {other:?}"),
        }
    }
}

/// The state of a simulated drive as a [`sim_drive`] code.
fn state_code(dev: &DriveDevice) -> u32 {
    match dev.state() {
        Cia402State::OperationEnabled => sim_drive::OPERATION_ENABLED,
        Cia402State::QuickStopActive => sim_drive::QUICK_STOP,
        Cia402State::Fault | Cia402State::FaultReactionActive => sim_drive::FAULT,
        Cia402State::ReadyToSwitchOn | Cia402State::SwitchedOn => sim_drive::READY,
        _ => sim_drive::DISABLED,
    }
}

/// The simulated EPOS4 served in the caller's thread on an in-process bus (`polyknee batch`
/// on a sim-wire profile): it serves whenever its host waits on the link
/// ([`LoopDrive::serve`]), so one thread runs host and drive in the lockstep chain's order. Its
/// clock is the one [`SimDrive`] has: the wall clock until the run's simulated time starts.
pub struct LoopDrive {
    device: DriveDevice,
    bus: MemoryEndpoint,
    virtual_ns: u64,
}

impl LoopDrive {
    /// Powers the drive on at its end `bus` of the in-process link.
    pub fn new(cfg: &DriveDeviceConfig, bus: MemoryEndpoint) -> Result<Self, SimDriveError> {
        let mut device = DriveDevice::new(cfg)?;
        device.power_on(now_ns());
        Ok(Self {
            device,
            bus,
            virtual_ns: 0,
        })
    }

    /// One pass: what arrived, the timers, the answers (lockstep: watches held until the run's
    /// clock starts).
    pub fn serve(&mut self) {
        let now = self.now_ns();
        serve(&mut self.device, &mut self.bus, now, self.virtual_ns == 0);
    }

    /// The drive's clock now, ns (the wall clock until [`LoopDrive::set_virtual_time`]).
    pub fn now_ns(&self) -> u64 {
        match self.virtual_ns {
            0 => now_ns(),
            v => v,
        }
    }

    /// From now on the drive's clock is `now_ns` (simulated time; never decreases): the first
    /// call restarts its watches there, as [`SimDrive::set_virtual_time`].
    pub fn set_virtual_time(&mut self, now_ns: u64) {
        let now_ns = now_ns.max(1);
        if self.virtual_ns == 0 {
            self.device.rebase_clock(now_ns);
        }
        self.virtual_ns = self.virtual_ns.max(now_ns);
    }

    /// The motor speed the drive commands now, rpm.
    pub fn velocity_command_rpm(&self) -> f64 {
        self.device.velocity_command_rpm(self.now_ns())
    }

    /// Tells the drive the motor's actual speed (reported in its TPDO), rpm.
    pub fn set_actual_velocity_rpm(&mut self, v: f64) {
        self.device.set_actual_velocity_rpm(v);
    }

    /// The drive's state as a [`sim_drive`] code.
    pub fn state_code(&self) -> u32 {
        state_code(&self.device)
    }

    /// Shows the drive the plant state about to be published ([`show_plant`]); its state
    /// code.
    pub fn show_plant(&mut self, sensors: &SimSensors, state: &mut PlantState) -> u32 {
        show_plant(&mut self.device, sensors, state)
    }
}

impl Drop for SimDrive {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
