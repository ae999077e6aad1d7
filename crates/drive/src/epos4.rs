//! The EPOS4 backend: [`DriveHost`] (the sans-IO CANopen core in `polyknee_common::canopen`)
//! on a CAN transport. Each period: RPDO1 (controlword + target velocity), SYNC, then the
//! TPDOs are decoded into the drive report. In lockstep a period's report is the TPDO answering
//! its SYNC, so the chain stays deterministic: `apply` never blocks, the runner waits on the link
//! ([`MotorBackend::wait_link`]) and takes the answer with [`MotorBackend::poll_answer`].
//!
//! Start-up ([`Epos4::connect`]) also recovers a drive that a previous instance left in
//! Fault (its heartbeat consumer tripped when that instance died): the host sends the
//! fault-reset edge up to `drive.fault_reset_attempts` times (`drive.reset_fault_at_start`)
//! and enables at 0 rpm; the supervisor's arming gate still decides when the motor moves.

use std::time::{Duration, Instant};

use polyknee_common::canopen::host::{DriveEvent, DriveHost, DriveHostError, HostPhase};
use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::canopen::{CanError, CanFrame, CanTransport, Cia402State};
use polyknee_common::msg::drive_state;
use polyknee_common::profile::Profile;
use polyknee_common::sensing::SensingConfig;
use polyknee_runtime::clock::now_ns;

use crate::backend::{DriveReport, MotorBackend};

mod tpdo2;
pub use tpdo2::TPDO2_MISSING_SYNCS;
use tpdo2::Tpdo2Watch;

/// A transport the backend can block on until a frame arrives.
pub trait CanLink: CanTransport {
    /// Waits until a frame may be readable or `timeout` passed.
    fn wait(&self, timeout: Duration);
    /// The run started at `start_ns` (clock ns; the motor's tick 0); default: nothing (the
    /// motor service's fault-injecting link times its windows from it).
    fn start_run(&mut self, _start_ns: u64) {}
}

impl CanLink for polyknee_transport::cannelloni::UdpCannelloni {
    fn wait(&self, timeout: Duration) {
        self.wait_readable(timeout);
    }
}

/// Fault texts kept in [`Epos4::faults`]; older ones are only counted.
pub const MAX_FAULTS_KEPT: usize = 16;

/// Fault resets the host tries by itself after one link fault (`drive.link_recovery_attempts`,
/// its default), each once the drive is heard again.
pub const LINK_RECOVERY_ATTEMPTS: u32 = 5;

/// The faults a lost or late CAN link causes: `polyknee_canopen::host_recovery`.
pub use polyknee_common::canopen::host_recovery::is_link_fault;

/// A `drive.interpolation_period_ms` that does not fit `run.rate_hz` (both keys named).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveConfigError {
    /// The control period is not a whole number of milliseconds in 1..=100.
    #[error(
        "drive.interpolation_period_ms = {set} ms cannot match run.rate_hz = {rate_hz} Hz (control period {period_us} µs): the EPOS4's 0x60C2 is set in whole ms here; choose run.rate_hz = 1000, 500, 250, 200 or 100, or set drive.interpolation_period_ms = 0 to turn the drive's RPDO timeout off"
    )]
    NotWholeMs {
        /// `drive.interpolation_period_ms`, ms.
        set: u8,
        /// `run.rate_hz`, Hz.
        rate_hz: u64,
        /// The control period, µs.
        period_us: u64,
    },
    /// Set to a period other than the control period.
    #[error(
        "drive.interpolation_period_ms = {set} ms does not match run.rate_hz = {rate_hz} Hz (control period {want} ms): set drive.interpolation_period_ms = {want}, leave it out (derived), or 0 to turn the drive's RPDO timeout off"
    )]
    Mismatch {
        /// `drive.interpolation_period_ms`, ms.
        set: u8,
        /// `run.rate_hz`, Hz.
        rate_hz: u64,
        /// The control period, ms.
        want: u8,
    },
}

/// Why the EPOS4 backend failed: start-up (with the drive's own reason) or the CAN link.
#[derive(Debug, thiserror::Error)]
pub enum Epos4Error {
    /// The host configuration is invalid.
    #[error("drive: {0}")]
    Config(#[from] polyknee_common::validate::ConfigError),
    /// The host refused to start.
    #[error("cannot start the drive host: {0}")]
    Start(#[source] DriveHostError),
    /// The drive faulted during start-up.
    #[error("EPOS4 node {node_id} start-up failed: {faults}")]
    StartupFault {
        /// CANopen node id.
        node_id: u8,
        /// The faults reported, joined.
        faults: String,
    },
    /// The drive did not reach Operation Enabled in time.
    #[error(
        "EPOS4 node {node_id} did not reach Operation Enabled within {timeout:?} (host phase {phase:?}{faults}); check the CAN wiring, bit rate and node id, or that plant-sim simulates the drive (`services.sim_epos4`)"
    )]
    NotEnabled {
        /// CANopen node id.
        node_id: u8,
        /// How long it was given.
        timeout: Duration,
        /// Where the host's start-up stood.
        phase: HostPhase,
        /// `""`, or `", "` and the faults reported.
        faults: String,
    },
    /// A frame could not be sent.
    #[error("motor: CAN send: {0}")]
    Send(#[source] CanError),
    /// Frames could not be received.
    #[error("motor: CAN receive: {0}")]
    Recv(#[source] CanError),
}

/// The profile's `[drive]` for this run: `drive.interpolation_period_ms` (0x60C2, the period
/// the drive expects RPDOs at and interpolates over) must be the control period of
/// `run.rate_hz`. Left at its default (2 ms) it is derived (`1000 / rate_hz` ms, as
/// `polyknee bench can-loopback` does); 0 keeps the drive's RPDO timeout off. Any other value
/// must match, except with the simulated drive (`services.sim_epos4`), where a longer period
/// only loosens the RPDO watchdog for loaded test machines (warned). Errors name both keys.
pub fn drive_config(p: &Profile) -> Result<DriveHostConfig, DriveConfigError> {
    let mut cfg = p.drive.clone();
    let period_ns = p.run.period_ns();
    let set = cfg.interpolation_period_ms;
    if set == 0 {
        tracing::warn!(
            "motor: drive.interpolation_period_ms = 0: the drive's RPDO timeout (0x8250) is off; only its heartbeat consumer (0x1016) watches this host"
        );
        return Ok(cfg);
    }
    let whole_ms =
        period_ns.is_multiple_of(1_000_000) && (1..=100).contains(&(period_ns / 1_000_000));
    if !whole_ms {
        return Err(DriveConfigError::NotWholeMs {
            set,
            rate_hz: p.run.rate_hz,
            period_us: period_ns / 1000,
        });
    }
    let want = (period_ns / 1_000_000) as u8;
    let default = DriveHostConfig::default().interpolation_period_ms;
    if set == want {
        return Ok(cfg);
    }
    if set == default {
        tracing::info!(
            "motor: drive.interpolation_period_ms = {want} ms from run.rate_hz = {} Hz (the default {default} ms is for 500 Hz)",
            p.run.rate_hz
        );
        cfg.interpolation_period_ms = want;
        return Ok(cfg);
    }
    if p.services.sim_epos4 && set > want {
        tracing::warn!(
            "motor: drive.interpolation_period_ms = {set} ms, but run.rate_hz = {} Hz is a {want} ms period: accepted for the simulated drive only (RPDO timeout {} ms)",
            p.run.rate_hz,
            3 * u32::from(set)
        );
        return Ok(cfg);
    }
    Err(DriveConfigError::Mismatch {
        set,
        rate_hz: p.run.rate_hz,
        want,
    })
}

/// How long a lockstep period waits for the TPDO answering its SYNC before it reports what the
/// host has (and says so), wall time.
pub const ANSWER_WAIT: Duration = Duration::from_millis(500);

/// How long the start of a run waits for the idle cycles' answers still in flight, wall time.
const START_DRAIN_WAIT: Duration = Duration::from_millis(100);

/// The most SYNCs whose answers are counted in flight.
const MAX_IN_FLIGHT: u64 = 8;

/// How long an idle cycle (before a run) waits for the TPDO answering its SYNC, wall time.
const IDLE_ANSWER_WAIT: Duration = Duration::from_millis(1);

/// A lockstep period waiting for the TPDOs of its SYNC.
#[derive(Debug, Clone, Copy)]
struct Awaiting {
    /// The count of TPDO1s seen that answers the SYNC.
    want: u64,
    /// The count of TPDO2s seen that answers the SYNC (`None`: TPDO2 not awaited).
    want2: Option<u64>,
    /// TPDO1s seen before the SYNC.
    tpdo1_before: u64,
    /// The period's (virtual) time, ns.
    now_ns: u64,
    /// When the wait began (wall).
    since: Instant,
}

/// The EPOS4 over CANopen.
///
/// During a run a fault the link caused ([`is_link_fault`]) is recovered by the host itself
/// (`polyknee_canopen::host_recovery`: once the drive answers again, fault reset and enable at
/// 0 rpm, up to `drive.link_recovery_attempts` times with `drive.reset_fault_at_start`); this
/// driver logs it and counts the recoveries.
pub struct Epos4<T> {
    host: DriveHost,
    bus: T,
    node_id: u8,
    lockstep: bool,
    tpdo1_seen: u64,
    last_now_ns: u64,
    /// Lockstep: the period whose TPDO is awaited.
    awaiting: Option<Awaiting>,
    /// SYNCs sent whose TPDO1 has not come yet (idle cycles with the drive Running, and every
    /// lockstep period): the answer to the next SYNC is the TPDO1 after those. A late answer
    /// (a busy machine deschedules the drive's thread for a few ms) is then never taken for a
    /// later SYNC's.
    in_flight: u64,
    /// The drive's TPDO2 (position and torque actual) as this driver follows it.
    tpdo2: Tpdo2Watch,
    /// `sensing.rated_torque_mnm` and the rest of `[sensing]` (0x6077 is ‰ of the rated
    /// torque).
    sensing: SensingConfig,
    /// Times the drive was re-enabled after a link fault.
    pub link_recoveries: u64,
    /// The last [`MAX_FAULTS_KEPT`] faults the host reported (EMCY, lost heartbeat, SDO
    /// aborts), oldest first, as readable text.
    pub faults: Vec<String>,
    /// Faults reported but no longer in `faults`.
    pub faults_dropped: u64,
}

impl<T: CanLink> Epos4<T> {
    /// Configures and enables the drive: the start-up script by SDO, NMT start, host heartbeat,
    /// CiA 402 to Operation Enabled. Fails with the drive's own reason (SDO abort, EMCY, no
    /// answer) after at most `timeout`. `sensing` gives the scale of the drive's torque actual
    /// (`sensing.rated_torque_mnm`).
    pub fn connect(
        cfg: &DriveHostConfig,
        sensing: &SensingConfig,
        bus: T,
        period_ns: u64,
        timeout: Duration,
    ) -> Result<Self, Epos4Error> {
        let host = DriveHost::new(cfg)?;
        if !cfg.map_tpdo2 {
            tracing::warn!(
                "motor: drive.map_tpdo2 = false: TPDO2 of node {} is not mapped; the motor's state carries no position or torque actual (sensing = 0)",
                cfg.node_id
            );
        }
        let mut me = Self {
            host,
            bus,
            node_id: cfg.node_id,
            lockstep: false,
            tpdo1_seen: 0,
            last_now_ns: 0,
            awaiting: None,
            in_flight: 0,
            tpdo2: Tpdo2Watch::new(cfg),
            sensing: sensing.clone(),
            link_recoveries: 0,
            faults: Vec::new(),
            faults_dropped: 0,
        };
        let t0 = Instant::now();
        let now = me.now(now_ns());
        me.host.start(now).map_err(Epos4Error::Start)?;
        let mut next_cycle = now;
        loop {
            let now = me.now(now_ns());
            me.pump(now)?;
            match me.host.status().phase {
                HostPhase::Running => return Ok(me),
                HostPhase::Enabling | HostPhase::FaultResetting if now >= next_cycle => {
                    me.host.set_target_rpm(0.0);
                    me.cycle(now);
                    me.flush()?;
                    next_cycle = now + period_ns;
                }
                HostPhase::Faulted => {
                    return Err(Epos4Error::StartupFault {
                        node_id: me.node_id,
                        faults: me.fault_text(),
                    });
                }
                _ => {}
            }
            if t0.elapsed() > timeout {
                return Err(Epos4Error::NotEnabled {
                    node_id: me.node_id,
                    timeout,
                    phase: me.host.status().phase,
                    faults: if me.faults.is_empty() {
                        String::new()
                    } else {
                        format!(", {}", me.fault_text())
                    },
                });
            }
            me.bus.wait(Duration::from_micros(500));
        }
    }

    /// The kept faults joined, with the number of older ones.
    fn fault_text(&self) -> String {
        let kept = self.faults.join("; ");
        if self.faults_dropped == 0 {
            kept
        } else {
            format!("{} earlier faults not shown; {kept}", self.faults_dropped)
        }
    }

    fn record_fault(&mut self, text: String) {
        if self.faults.len() >= MAX_FAULTS_KEPT {
            self.faults.remove(0);
            self.faults_dropped += 1;
        }
        self.faults.push(text);
    }

    fn now(&mut self, t: u64) -> u64 {
        self.last_now_ns = self.last_now_ns.max(t);
        self.last_now_ns
    }

    fn flush(&mut self) -> Result<(), Epos4Error> {
        while let Some(f) = self.host.poll_transmit() {
            self.bus.send(&f).map_err(Epos4Error::Send)?;
        }
        Ok(())
    }

    fn handle(&mut self, now: u64, f: &CanFrame) {
        if f.id() == 0x180 + u16::from(self.node_id) {
            self.tpdo1_seen += 1;
            self.in_flight = self.in_flight.saturating_sub(1);
        }
        self.tpdo2.on_frame(self.node_id, f);
        self.host.handle_frame(now, f);
    }

    /// One host cycle (RPDO1 and SYNC), counted.
    fn cycle(&mut self, now: u64) {
        self.host.cycle(now);
        self.tpdo2.syncs += 1;
    }

    /// A SYNC just sent will be answered (the drive Running, or a lockstep period that waits
    /// for it): its TPDOs are in flight, after those already in flight. At most
    /// [`MAX_IN_FLIGHT`] are counted (a drive that stopped answering is the host's to find).
    fn expect_answer(&mut self) {
        self.in_flight = (self.in_flight + 1).min(MAX_IN_FLIGHT);
        if self.tpdo2.awaited() {
            self.tpdo2.in_flight = (self.tpdo2.in_flight + 1).min(MAX_IN_FLIGHT);
        }
    }

    /// After the answer to a SYNC sent with the drive Running: the missing-TPDO2 check.
    fn check_tpdo2(&mut self, tpdo1_before: u64) {
        if self.host.status().phase != HostPhase::Running || self.tpdo1_seen == tpdo1_before {
            return;
        }
        if let Some(text) = self.tpdo2.after_answered_sync(self.node_id) {
            tracing::error!("{text}");
            self.record_fault(text);
        }
    }

    /// Feeds every received frame and the timers to the host, sends what it wants to send.
    fn pump(&mut self, now: u64) -> Result<(), Epos4Error> {
        while let Some(f) = self.bus.recv().map_err(Epos4Error::Recv)? {
            self.handle(now, &f);
        }
        self.host.handle_timeout(now);
        self.flush()?;
        while let Some(ev) = self.host.poll_event() {
            match ev {
                DriveEvent::Fault { text, .. } => {
                    tracing::error!("motor: drive fault: {text}");
                    self.record_fault(text);
                }
                DriveEvent::Enabled => tracing::info!("motor: drive Enabled"),
                DriveEvent::LinkRecovering { attempt, of } => tracing::warn!(
                    "motor: node {} faulted on the CAN link ({}); the drive answers again: fault reset and re-enable at 0 rpm (attempt {attempt} of {of})",
                    self.node_id,
                    self.faults.last().map_or("", String::as_str),
                ),
                DriveEvent::LinkRecovered { .. } => {
                    self.link_recoveries += 1;
                    tracing::warn!(
                        "motor: node {} re-enabled after a CAN link fault (at 0 rpm; the guard ramps from 0)",
                        self.node_id
                    );
                }
                DriveEvent::HeartbeatLost { silent_ms } => {
                    let text = format!("node {} heartbeat silent for {silent_ms} ms", self.node_id);
                    tracing::error!("motor: drive fault: {text}");
                    self.record_fault(text);
                }
                DriveEvent::FaultResetAtStart { text, .. } => {
                    tracing::warn!("motor: {text}");
                }
                DriveEvent::ShutdownUnconfirmed { text } => {
                    tracing::error!("motor: {text}");
                    self.record_fault(text);
                }
                other => tracing::info!("motor: drive {other:?}"),
            }
        }
        Ok(())
    }

    fn report(&self) -> DriveReport {
        let st = self.host.status();
        let v = f64::from(st.velocity_rpm);
        let faulted = st.phase == HostPhase::Faulted;
        let sensed = self.tpdo2.fresh();
        DriveReport {
            position_inc: sensed.then_some(st.position_inc),
            torque_mnm: sensed.then(|| self.sensing.mnm_of_permille(st.torque_permille)),
            speed_start_rpm: v,
            speed_rpm: v,
            // 0x603F from TPDO2 (or the last EMCY) whenever the drive has one; 1 for a host-side
            // fault without a drive code (heartbeat or feedback lost)
            fault_code: match st.error_code {
                0 if faulted => 1,
                c => u32::from(c),
            },
            drive_state: Some(reported_state(st.phase, st.state)),
        }
    }

    /// Whether the TPDOs awaited by `a` came.
    fn answered(&self, a: &Awaiting) -> bool {
        self.tpdo1_seen >= a.want && a.want2.is_none_or(|w| self.tpdo2.seen >= w)
    }

    /// A lockstep period gave up on its TPDOs ([`ANSWER_WAIT`]): says which did not come; if
    /// they come after all they are not the next SYNC's answers. A TPDO2 that never came at
    /// all is missing from then on (reported once, no longer awaited).
    fn give_up_waiting(&mut self, a: &Awaiting) {
        let ms = ANSWER_WAIT.as_millis();
        if self.tpdo1_seen < a.want {
            // still counted in flight: if it comes after all it is not the next SYNC's
            tracing::warn!(
                "motor: no TPDO from node {} within {ms} ms of SYNC",
                self.node_id
            );
        }
        let Some(want2) = a.want2.filter(|w| self.tpdo2.seen < *w) else {
            return;
        };
        if self.tpdo2.seen == 0 && self.tpdo1_seen >= a.want {
            let text = self.tpdo2.give_up(self.node_id);
            tracing::error!("{text}");
            self.record_fault(text);
        } else {
            tracing::warn!(
                "motor: no TPDO2 from node {} within {ms} ms of SYNC ({} of {want2} seen)",
                self.node_id,
                self.tpdo2.seen
            );
        }
    }

    /// Disables the drive and stops it (NMT), waiting up to `timeout` for it to confirm.
    pub fn disable(&mut self, timeout: Duration) {
        let now = self.now(now_ns());
        if self.host.shutdown(now).is_err() {
            return;
        }
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            let now = self.now(now_ns());
            if self.pump(now).is_err() || self.host.status().phase == HostPhase::Stopped {
                return;
            }
            self.cycle(now);
            let _ = self.flush();
            self.bus.wait(Duration::from_millis(1));
        }
    }
}

impl<T: CanLink> MotorBackend for Epos4<T> {
    fn apply(
        &mut self,
        now_ns_in: u64,
        speed_rpm: f64,
        enabled: bool,
        _dt_s: f64,
    ) -> Option<DriveReport> {
        let now = self.now(now_ns_in);
        let seen = self.tpdo1_seen;
        self.host
            .set_target_rpm(if enabled { speed_rpm } else { 0.0 });
        self.cycle(now);
        if !self.lockstep {
            if let Err(e) = self.flush().and_then(|_| self.pump(now)) {
                tracing::error!("{e}");
            }
            // real time: the TPDOs of the previous SYNCs (this one's come during the period)
            self.check_tpdo2(seen);
            return Some(self.report());
        }
        // lockstep: the TPDO1 and TPDO2 of this SYNC are awaited (virtual time stays `now`),
        // after those of earlier SYNCs still in flight
        self.expect_answer();
        let want = self.tpdo1_seen + self.in_flight;
        let want2 = self
            .tpdo2
            .awaited()
            .then(|| self.tpdo2.seen + self.tpdo2.in_flight);
        if let Err(e) = self.flush().and_then(|_| self.pump(now)) {
            tracing::error!("{e}");
        }
        let a = Awaiting {
            want,
            want2,
            tpdo1_before: seen,
            now_ns: now,
            since: Instant::now(),
        };
        if self.answered(&a) {
            self.check_tpdo2(seen);
            return Some(self.report());
        }
        self.awaiting = Some(a);
        None
    }

    fn poll_answer(&mut self) -> Option<DriveReport> {
        let a = self.awaiting?;
        if let Err(e) = self.pump(a.now_ns) {
            tracing::error!("{e}");
        } else if !self.answered(&a) {
            if a.since.elapsed() < ANSWER_WAIT {
                return None;
            }
            self.give_up_waiting(&a);
        }
        self.check_tpdo2(a.tpdo1_before);
        self.awaiting = None;
        Some(self.report())
    }

    fn wait_link(&self, timeout: Duration) {
        self.bus.wait(timeout);
    }

    fn set_lockstep(&mut self, on: bool) {
        self.lockstep = on;
    }

    fn start_run(&mut self, start_ns: u64) {
        self.bus.start_run(start_ns);
        // the idle cycles' answers still in flight come in now (at most START_DRAIN_WAIT, wall
        // time): the run's first SYNC then starts the count afresh, and a drive that left a
        // counted SYNC unanswered costs no period a wait
        let t0 = Instant::now();
        while (self.in_flight > 0 || self.tpdo2.in_flight > 0) && t0.elapsed() < START_DRAIN_WAIT {
            self.bus.wait(IDLE_ANSWER_WAIT);
            let now = self.now(now_ns());
            if let Err(e) = self.pump(now) {
                tracing::error!("{e}");
                break;
            }
        }
        self.in_flight = 0;
        self.tpdo2.in_flight = 0;
    }

    fn shutdown(&mut self) {
        self.disable(Duration::from_millis(500));
    }

    fn idle(&mut self, now_ns_in: u64) {
        let now = self.now(now_ns_in);
        let seen = self.tpdo1_seen;
        let seen2 = self.tpdo2.seen;
        self.host.set_target_rpm(0.0);
        // the answers to this SYNC are counted in flight before it goes out (those of earlier
        // ones stay counted), so a lockstep run's first period does not take a late one for
        // the answer to its own SYNC (every period would then report the TPDOs of the one
        // before); with no PDOs flowing nothing is in flight
        let running = self.host.status().phase == HostPhase::Running;
        // the drive answers SYNC with its TPDOs whenever it is NMT operational
        let answers = matches!(
            self.host.status().phase,
            HostPhase::Enabling
                | HostPhase::Running
                | HostPhase::QuickStopping
                | HostPhase::FaultResetting
        );
        self.cycle(now);
        if answers {
            self.expect_answer();
        } else {
            self.in_flight = 0;
            self.tpdo2.in_flight = 0;
        }
        if let Err(e) = self.flush().and_then(|_| self.pump(now)) {
            tracing::error!("{e}");
            return;
        }
        if !running {
            return;
        }
        // take the answers to this SYNC here (briefly)
        let t0 = Instant::now();
        let missing2 = |me: &Self| me.tpdo2.awaited() && me.tpdo2.seen == seen2;
        while (self.tpdo1_seen == seen || missing2(self)) && t0.elapsed() < IDLE_ANSWER_WAIT {
            self.bus.wait(IDLE_ANSWER_WAIT);
            let now = self.now(now_ns());
            if let Err(e) = self.pump(now) {
                tracing::error!("{e}");
                return;
            }
        }
        self.check_tpdo2(seen);
    }
}

impl CanLink for polyknee_transport::socketcan::SocketCanTransport {
    fn wait(&self, timeout: Duration) {
        self.wait_readable(timeout);
    }
}

/// The drive's state as a [`drive_state`] code, from the host's phase and the last statusword's
/// CiA 402 state: FAULT while the host is faulted; while the PDOs run, RUNNING = Operation
/// enabled, FAULT = Fault or Fault reaction active, DISABLED = any other state (or none seen);
/// DISABLED while the link is being (re-)established or shut down, when the last statusword is
/// the one from before (the drive is not following commands, and the velocity beside it is
/// stale).
fn reported_state(phase: HostPhase, state: Option<Cia402State>) -> u32 {
    match phase {
        HostPhase::Faulted => drive_state::FAULT,
        HostPhase::Enabling
        | HostPhase::Running
        | HostPhase::QuickStopping
        | HostPhase::FaultResetting => match state {
            Some(Cia402State::OperationEnabled) => drive_state::RUNNING,
            Some(Cia402State::Fault | Cia402State::FaultReactionActive) => drive_state::FAULT,
            _ => drive_state::DISABLED,
        },
        HostPhase::Idle
        | HostPhase::Booting
        | HostPhase::Configuring
        | HostPhase::ShuttingDown
        | HostPhase::Stopped => drive_state::DISABLED,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::canopen::host::FaultKind;

    fn profile(rate_hz: u64, period_ms: u8, sim: bool) -> Profile {
        let mut p = Profile::default();
        p.run.rate_hz = rate_hz;
        p.drive.interpolation_period_ms = period_ms;
        p.services.sim_epos4 = sim;
        p
    }

    #[test]
    fn interpolation_period_is_derived_from_the_rate_or_checked_against_it() {
        let ms = |p: &Profile| drive_config(p).map(|c| c.interpolation_period_ms);
        assert_eq!(ms(&profile(1000, 2, false)), Ok(1)); // default → derived
        assert_eq!(ms(&profile(500, 2, false)), Ok(2));
        assert_eq!(ms(&profile(250, 4, false)), Ok(4));
        assert_eq!(ms(&profile(1000, 0, false)), Ok(0)); // RPDO timeout off
        assert_eq!(ms(&profile(500, 50, true)), Ok(50)); // simulated drive: looser watchdog
        let err = ms(&profile(500, 5, false)).unwrap_err().to_string();
        assert_eq!(
            err,
            "drive.interpolation_period_ms = 5 ms does not match run.rate_hz = 500 Hz (control period 2 ms): set drive.interpolation_period_ms = 2, leave it out (derived), or 0 to turn the drive's RPDO timeout off"
        );
        let err = ms(&profile(2000, 2, false)).unwrap_err().to_string();
        assert!(
            err.contains("run.rate_hz = 2000 Hz") && err.contains("drive.interpolation_period_ms"),
            "{err}"
        );
    }

    #[test]
    fn only_faults_of_the_link_are_reset_by_themselves() {
        for (kind, code) in [
            (FaultKind::FeedbackLost, 5),
            (FaultKind::HeartbeatLost, 140),
            (FaultKind::Emcy, 0x8250),
            (FaultKind::Emcy, 0x8130),
            (FaultKind::FaultResetRefused, 0x8250),
            (FaultKind::BootTimeout, 0),
        ] {
            assert!(is_link_fault(kind, code), "{kind:?} {code:#x}");
        }
        for (kind, code) in [
            (FaultKind::Emcy, 0x2310), // overcurrent
            (FaultKind::DriveFault, 0x4210),
            (FaultKind::FaultResetRefused, 0x2310),
            (FaultKind::SdoAbort, 0x0609_0030),
            (FaultKind::Identity, 0),
        ] {
            assert!(!is_link_fault(kind, code), "{kind:?} {code:#x}");
        }
    }

    #[test]
    fn a_statusword_from_before_a_link_reset_is_not_reported_as_running() {
        let enabled = Some(Cia402State::OperationEnabled);
        assert_eq!(
            reported_state(HostPhase::Running, enabled),
            drive_state::RUNNING
        );
        assert_eq!(
            reported_state(HostPhase::Faulted, enabled),
            drive_state::FAULT
        );
        // re-establishing after a CAN link fault: the last TPDO said Operation enabled
        for phase in [
            HostPhase::Booting,
            HostPhase::Configuring,
            HostPhase::Stopped,
        ] {
            assert_eq!(
                reported_state(phase, enabled),
                drive_state::DISABLED,
                "{phase:?}"
            );
        }
        assert_eq!(
            reported_state(HostPhase::Running, Some(Cia402State::Fault)),
            drive_state::FAULT
        );
        assert_eq!(
            reported_state(HostPhase::Enabling, None),
            drive_state::DISABLED
        );
    }
}
