//! [`DriveDevice`]: the simulated Maxon EPOS4 node (EPOS4 Firmware Specification), sans-IO. It speaks the same
//! frames as the real drive, starts from the real factory defaults (no heartbeat consumer, no
//! RPDO timeout, all four RPDOs valid) and models: NMT slave with boot-up, heartbeat producer
//! (0x1017) and consumer (0x1016, armed by the first heartbeat, reaction 0x6007 + 0x1029),
//! expedited SDO server with abort codes, PDOs per the mapping in its object dictionary
//! (SYNC-latched or event), the CiA 402 machine with quick-stop and fault-reaction ramps, CSV
//! velocity following, the RPDO timeout 0x8250, EMCY and the 0x1003 history.
//!
//! It has no motor model: the caller (plant-sim) reads [`DriveDevice::velocity_command_rpm`],
//! runs its motor model and reports back with [`DriveDevice::set_actual_velocity_rpm`].

use std::collections::VecDeque;

use super::cia402::{Cia402State, Controlword, Statusword};
use super::device_od::ObjectDictionary;
use super::frame::{CanFrame, CobFunction, NodeId, PdoNum, classify};
use super::nmt::{Heartbeat, NmtCommand, NmtCommandSpecifier, NmtState};
use super::sdo::SdoAbortCode;
use polyknee_validate::{ConfigError, check_range_u64};

/// Settings of the simulated drive that are not in its object dictionary (section e.g.
/// `plant.epos4`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveDeviceConfig {
    /// CANopen node-ID, 1..=127 (DIP switch / 0x2000; default 1).
    pub node_id: u8,
    /// RPDO timeout tolerance: 0x8250 is raised when no RPDO arrived for this many
    /// interpolation periods (0x60C2) in CSV with Operation enabled (default 3; the real
    /// drive's tolerance is an open point, docs/HARDWARE.md, open points [V]).
    pub rpdo_timeout_periods: u32,
}

impl Default for DriveDeviceConfig {
    fn default() -> Self {
        Self {
            node_id: 1,
            rpdo_timeout_periods: 3,
        }
    }
}

impl DriveDeviceConfig {
    /// Checks every field's range.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range_u64(prefix, "node_id", u64::from(self.node_id), 1, 127, "")?;
        check_range_u64(
            prefix,
            "rpdo_timeout_periods",
            u64::from(self.rpdo_timeout_periods),
            1,
            1000,
            "periods",
        )
    }
}

/// Something the simulated drive did, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceEvent {
    /// The NMT state changed.
    Nmt {
        /// New state.
        to: NmtState,
    },
    /// The CiA 402 state changed.
    State {
        /// Previous state.
        from: Cia402State,
        /// New state.
        to: Cia402State,
    },
    /// An EMCY was produced (code 0 = error reset).
    Emcy {
        /// Error code.
        code: u16,
    },
    /// The heartbeat consumer lost `node`.
    HeartbeatTimeout {
        /// The silent producer.
        node: u8,
    },
}

/// A deceleration towards 0 rpm in progress (quick stop or fault reaction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Ramp {
    pub(crate) start_ns: u64,
    pub(crate) start_rpm: f64,
    /// rpm/s; infinite = immediate.
    pub(crate) decel_rpm_per_s: f64,
    /// The state entered when the ramp reaches 0.
    pub(crate) then: Cia402State,
}

impl Ramp {
    pub(crate) fn value(&self, now_ns: u64) -> f64 {
        let dt = now_ns.saturating_sub(self.start_ns) as f64 * 1e-9;
        let left = (self.start_rpm.abs() - self.decel_rpm_per_s * dt).max(0.0);
        left.copysign(self.start_rpm)
    }

    pub(crate) fn end_ns(&self) -> u64 {
        let t = self.start_rpm.abs() / self.decel_rpm_per_s;
        if t.is_finite() && t >= 0.0 {
            self.start_ns.saturating_add((t * 1e9).ceil() as u64)
        } else {
            self.start_ns
        }
    }
}

/// One heartbeat consumer entry of 0x1016.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Consumer {
    pub(crate) node: u8,
    pub(crate) time_ms: u16,
    /// Time of the last heartbeat; `None` until the first one (not armed).
    pub(crate) last_ns: Option<u64>,
}

/// The simulated EPOS4. Calling contract (as `DriveHost`, quinn-proto's `Connection`): call
/// [`power_on`](Self::power_on) once; feed every received frame to
/// [`handle_frame`](Self::handle_frame) and call [`handle_timeout`](Self::handle_timeout) when
/// [`poll_timeout`](Self::poll_timeout) is due; after each `handle_*` drain
/// [`poll_transmit`](Self::poll_transmit), then [`poll_event`](Self::poll_event). `now_ns`
/// never decreases (a smaller value is treated as the last one). No I/O, no clock.
#[derive(Debug, Clone)]
pub struct DriveDevice {
    pub(crate) node: NodeId,
    pub(crate) cfg: DriveDeviceConfig,
    pub(crate) od: ObjectDictionary,
    /// The "EEPROM" (0x1010 save, 0x1011 restore); loaded at power-on and by NMT resets.
    pub(crate) saved: ObjectDictionary,
    pub(crate) powered: bool,
    pub(crate) nmt: NmtState,
    pub(crate) now_ns: u64,
    pub(crate) hb_next_ns: Option<u64>,
    pub(crate) consumers: [Consumer; 2],
    /// 0x8130/0x8120: a fault reset is ignored until NMT Reset Communication.
    pub(crate) reset_comm_required: bool,
    pub(crate) state: Cia402State,
    pub(crate) last_cw: Controlword,
    pub(crate) ramp: Option<Ramp>,
    pub(crate) error_code: u16,
    pub(crate) error_register: u8,
    pub(crate) history: VecDeque<u32>,
    pub(crate) warning: bool,
    pub(crate) actual_velocity_rpm: f64,
    pub(crate) actual_position_inc: i32,
    pub(crate) actual_torque_permille: i16,
    /// Values of each SYNC-type RPDO received since the last SYNC.
    pub(crate) rpdo_latch: [Option<[u32; 12]>; 4],
    pub(crate) last_rpdo_ns: Option<u64>,
    pub(crate) tpdo_sync_count: [u8; 4],
    /// Last transmitted payload and time of each TPDO (change detection and inhibit time).
    pub(crate) tpdo_last: [Option<(u64, CanFrame)>; 4],
    pub(crate) tpdo_due_ns: [Option<u64>; 4],
    pub(crate) outbox: VecDeque<CanFrame>,
    pub(crate) events: VecDeque<DeviceEvent>,
}

impl DriveDevice {
    /// A powered-off drive at factory defaults. Errors name the bad config field.
    pub fn new(cfg: &DriveDeviceConfig) -> Result<Self, ConfigError> {
        cfg.validate("")?;
        let node = NodeId::new(cfg.node_id).map_err(|_| {
            polyknee_validate::relation_error("", "node_id", cfg.node_id.to_string(), "1..=127")
        })?;
        let od = ObjectDictionary::factory(node);
        Ok(Self {
            node,
            cfg: cfg.clone(),
            saved: od.clone(),
            od,
            powered: false,
            nmt: NmtState::PreOperational,
            now_ns: 0,
            hb_next_ns: None,
            consumers: [Consumer::default(); 2],
            reset_comm_required: false,
            state: Cia402State::NotReadyToSwitchOn,
            last_cw: Controlword::default(),
            ramp: None,
            error_code: 0,
            error_register: 0,
            history: VecDeque::new(),
            warning: false,
            actual_velocity_rpm: 0.0,
            actual_position_inc: 0,
            actual_torque_permille: 0,
            rpdo_latch: [None; 4],
            last_rpdo_ns: None,
            tpdo_sync_count: [0; 4],
            tpdo_last: [None; 4],
            tpdo_due_ns: [None; 4],
            outbox: VecDeque::new(),
            events: VecDeque::new(),
        })
    }

    /// Power on (or power cycle): parameters from the saved set, errors cleared, boot-up
    /// `700+n#00`, Pre-operational, Switch on disabled.
    pub fn power_on(&mut self, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        self.powered = true;
        self.od = self.saved.clone();
        self.error_code = 0;
        self.error_register = 0;
        self.history.clear();
        self.reset_comm_required = false;
        self.ramp = None;
        self.last_cw = Controlword::default();
        self.set_state(Cia402State::SwitchOnDisabled); // transition 1 after the self-test
        self.boot();
    }

    /// Boot-up after power-on or an NMT reset: restart the communication state.
    fn boot(&mut self) {
        self.consumers = self.consumers_from_od();
        self.rpdo_latch = [None; 4];
        self.tpdo_sync_count = [0; 4];
        self.tpdo_last = [None; 4];
        self.tpdo_due_ns = [None; 4];
        self.last_rpdo_ns = None;
        self.outbox.push_back(
            Heartbeat {
                node: self.node,
                state: NmtState::BootUp,
            }
            .emit(),
        );
        self.set_nmt(NmtState::PreOperational);
        self.schedule_heartbeat();
    }

    pub(crate) fn schedule_heartbeat(&mut self) {
        let ms = self.od.value(0x1017, 0) as u64;
        self.hb_next_ns = (ms > 0).then(|| self.now_ns + ms * 1_000_000);
    }

    pub(crate) fn consumers_from_od(&self) -> [Consumer; 2] {
        let entry = |sub| {
            let raw = self.od.raw(0x1016, sub);
            Consumer {
                node: ((raw >> 16) & 0xFF) as u8,
                time_ms: (raw & 0xFFFF) as u16,
                last_ns: None,
            }
        };
        [entry(1), entry(2)]
    }

    pub(crate) fn set_nmt(&mut self, to: NmtState) {
        if self.nmt != to {
            self.nmt = to;
            self.events.push_back(DeviceEvent::Nmt { to });
            if to == NmtState::Operational {
                self.tpdo_last = [None; 4]; // event PDOs send their current value
            }
        }
    }

    pub(crate) fn set_state(&mut self, to: Cia402State) {
        if self.state != to {
            let from = self.state;
            self.state = to;
            self.events.push_back(DeviceEvent::State { from, to });
        }
    }

    /// Processes one received frame. Frames for other nodes and malformed frames are ignored
    /// (a wrong-length RPDO raises 0x8210, as on the EPOS4).
    pub fn handle_frame(&mut self, now_ns: u64, frame: &CanFrame) {
        if !self.powered {
            return;
        }
        self.handle_timeout(now_ns);
        match classify(frame.id()) {
            CobFunction::Nmt => {
                if let Ok(cmd) = NmtCommand::parse(frame)
                    && cmd.addresses(self.node)
                {
                    self.on_nmt(cmd.command);
                }
            }
            CobFunction::Sync => {
                if frame.len() <= 1 {
                    self.on_sync();
                }
            }
            CobFunction::SdoRx(n) if n == self.node => self.on_sdo(frame),
            CobFunction::Heartbeat(_) => {
                if let Ok(hb) = Heartbeat::parse(frame) {
                    self.on_heartbeat(hb);
                }
            }
            _ => self.on_maybe_rpdo(frame),
        }
        self.after_handle();
    }

    fn on_nmt(&mut self, cmd: NmtCommandSpecifier) {
        match cmd {
            NmtCommandSpecifier::Start => self.set_nmt(NmtState::Operational),
            NmtCommandSpecifier::Stop => self.set_nmt(NmtState::Stopped),
            NmtCommandSpecifier::EnterPreOperational => self.set_nmt(NmtState::PreOperational),
            NmtCommandSpecifier::ResetNode => {
                let now = self.now_ns;
                self.power_on(now);
            }
            NmtCommandSpecifier::ResetCommunication => {
                let saved = self.saved.clone();
                self.od.restore_range(&saved, 0x1000, 0x1FFF);
                self.reset_comm_required = false;
                self.boot();
            }
        }
    }

    fn on_heartbeat(&mut self, hb: Heartbeat) {
        let now = self.now_ns;
        for c in self.consumers.iter_mut() {
            if c.node == hb.node.get() && c.time_ms > 0 {
                // monitoring starts with the first heartbeat, not the boot-up (CANopenNode)
                c.last_ns = (hb.state != NmtState::BootUp).then_some(now);
            }
        }
    }

    /// The caller's clock changes (a simulated drive goes from wall time to a lockstep run's
    /// simulated time at `now_ns`): the watches running on the old clock — the RPDO timeout
    /// and the heartbeat consumers — restart at `now_ns`, so the jump between the clocks is not
    /// taken for a silent host. `now_ns` becomes the drive's time even when it is earlier. The
    /// drive's own timers (heartbeat producer, event TPDOs) keep their times.
    pub fn rebase_clock(&mut self, now_ns: u64) {
        self.now_ns = now_ns;
        if self.last_rpdo_ns.is_some() {
            self.last_rpdo_ns = Some(now_ns);
        }
        for c in &mut self.consumers {
            if c.last_ns.is_some() {
                c.last_ns = Some(now_ns);
            }
        }
    }

    /// Runs every timer due at `now_ns`: heartbeat producer, consumer timeouts, ramp ends,
    /// the RPDO timeout and inhibited event TPDOs.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        if !self.powered {
            return;
        }
        self.now_ns = self.now_ns.max(now_ns);
        let now = self.now_ns;
        if let Some(due) = self.hb_next_ns.filter(|&t| t <= now) {
            let ms = self.od.value(0x1017, 0).max(1) as u64;
            self.outbox.push_back(
                Heartbeat {
                    node: self.node,
                    state: self.nmt,
                }
                .emit(),
            );
            // keep the period; skip periods that were missed entirely
            let period = ms * 1_000_000;
            self.hb_next_ns = Some(due + period * ((now - due) / period + 1));
        }
        for i in 0..2 {
            let c = self.consumers[i];
            if let Some(last) = c.last_ns
                && now >= last + u64::from(c.time_ms) * 1_000_000
            {
                self.consumers[i].last_ns = None;
                self.on_consumer_timeout(c.node);
            }
        }
        self.motion_timers();
        self.after_handle();
    }

    fn on_consumer_timeout(&mut self, node: u8) {
        self.events
            .push_back(DeviceEvent::HeartbeatTimeout { node });
        self.raise_error(super::emcy::codes::HEARTBEAT);
        self.reset_comm_required = true;
        match self.od.value(0x1029, 1) {
            0 if self.nmt == NmtState::Operational => self.set_nmt(NmtState::PreOperational),
            2 => self.set_nmt(NmtState::Stopped),
            _ => {}
        }
    }

    fn after_handle(&mut self) {
        self.event_tpdos();
    }

    /// The next frame to send.
    pub fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.outbox.pop_front()
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.events.pop_front()
    }

    /// When [`handle_timeout`](Self::handle_timeout) must next be called, ns.
    pub fn poll_timeout(&self) -> Option<u64> {
        if !self.powered {
            return None;
        }
        let consumers = self
            .consumers
            .iter()
            .filter_map(|c| c.last_ns.map(|t| t + u64::from(c.time_ms) * 1_000_000));
        [
            self.hb_next_ns,
            self.ramp.map(|r| r.end_ns()),
            self.rpdo_deadline_ns(),
        ]
        .into_iter()
        .flatten()
        .chain(consumers)
        .chain(self.tpdo_due_ns.iter().flatten().copied())
        .min()
    }

    /// The node-ID.
    pub fn node_id(&self) -> NodeId {
        self.node
    }
    /// CiA 402 state.
    pub fn state(&self) -> Cia402State {
        self.state
    }
    /// NMT state (Pre-operational before power-on).
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }
    /// Error code 0x603F (0 = none).
    pub fn error_code(&self) -> u16 {
        self.error_code
    }
    /// Modes of operation display 0x6061 (9 = CSV).
    pub fn mode_of_operation(&self) -> i8 {
        self.od.value(0x6061, 0) as i8
    }
    /// The statusword the drive would send now.
    pub fn statusword(&self) -> Statusword {
        Statusword(self.statusword_bits())
    }
    /// True while a fault reset is ignored until NMT Reset Communication (after 0x8130).
    pub fn reset_communication_required(&self) -> bool {
        self.reset_comm_required
    }

    /// Reports the motor speed from the caller's motor model, rpm (0x606C; NaN reads as 0).
    pub fn set_actual_velocity_rpm(&mut self, v: f64) {
        self.actual_velocity_rpm = if v.is_finite() { v } else { 0.0 };
    }
    /// Reports the motor position, increments (0x6064).
    pub fn set_actual_position_inc(&mut self, p: i32) {
        self.actual_position_inc = p;
    }
    /// Reports the motor torque, per mille of the rated torque (0x6077).
    pub fn set_actual_torque_permille(&mut self, t: i16) {
        self.actual_torque_permille = t;
    }
    /// Sets or clears statusword bit 7 (warning), to catch `==` decoding on the host.
    pub fn set_warning(&mut self, on: bool) {
        self.warning = on;
    }

    /// Raises device error `code` at `now_ns` as the drive would (EMCY, 0x603F, 0x1001,
    /// 0x1003, then the reaction of the code's class: disable, 0x605E, 0x6007 or warning).
    pub fn inject_fault(&mut self, now_ns: u64, code: u16) {
        if !self.powered || code == 0 {
            return;
        }
        self.handle_timeout(now_ns);
        self.raise_error(code);
        self.after_handle();
    }

    /// Reads an object as an SDO upload would (statusword and actual values are live).
    pub fn read_object(&self, index: u16, sub: u8) -> Result<u32, SdoAbortCode> {
        self.od.lookup(index, sub)?;
        Ok(self.object_raw(index, sub))
    }

    /// The PDO number whose configured COB-ID is `id`, for RPDOs (`rx`) or TPDOs.
    pub(crate) fn pdo_by_cob(&self, id: u16, rx: bool) -> Option<PdoNum> {
        let base = if rx { 0x1400 } else { 0x1800 };
        PdoNum::ALL.into_iter().find(|p| {
            let cob = self.od.raw(base + p.offset(), 1);
            cob & super::device_od::COB_INVALID == 0 && (cob & 0x7FF) as u16 == id
        })
    }
}
