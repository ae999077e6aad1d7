//! [`DriveHost`]: the motor service's CANopen core for one EPOS4 in Cyclic Synchronous
//! Velocity mode (docs/HARDWARE.md, drive start-up). Sans-IO: it turns calls and received frames into frames to
//! send, timers and events.
//!
//! Life cycle (each arrow is driven by frames, timers or `cycle`):
//! ```text
//! start → SDO 0x6040 = 0x0002 (quick stop: a drive a dead host left enabled must not keep
//!   its last target while Reset Communication disarms 0x1016) → NMT Reset Communication
//!   → boot-up → SDO script (identity, limits, reactions, heartbeat consumer 0x1016, 0x1017,
//!   0x60C2, mode 9, PDO mapping, unused RPDOs off)
//!   → host heartbeat on → NMT start → Enabling (0x06 → 0x07 → 0x0F, target 0) → Running
//!   (Running once a TPDO1 shows Operation enabled after two cycles of 0x0F: the TPDO is
//!   sampled at SYNC before the RPDO acts, so an earlier one may be a previous session's)
//! Enabling finds the drive in Fault at start-up (`reset_fault_at_start`): FaultResetAtStart
//!   event (0x603F decoded) → cw 0x0000 ×2 cycles → 0x0080 until not Fault, up to
//!   `fault_reset_attempts` times → Enabling; still Fault → Faulted (FaultResetRefused)
//! Running: each cycle RPDO1 (controlword 0x000F + target rpm) then SYNC
//! fault (EMCY, statusword, heartbeat or feedback lost) → Faulted (cw 0x0000, target 0)
//! fault_reset → [NMT Reset Communication + script for 0x8130/0x8120 or a lost drive]
//!   → cw 0x0000 ×2 cycles → 0x0080 until not Fault → Enabling → Running
//! shutdown → cw 0x0006 until Ready to switch on → 0x1016:01 = 0 (disarm the drive's
//!   watchdog) → NMT Stop → host heartbeat off → Stopped
//!   not confirmed in `shutdown_timeout_ms` → cw 0x0002 (quick stop) → NMT Enter
//!   Pre-operational → host heartbeat off, 0x1016 left armed → ShutdownUnconfirmed → Stopped
//! ```

use std::collections::VecDeque;

use super::cia402::{Cia402State, Controlword, controlword_toward_enabled};
use super::emcy::{self, Emcy};
use super::frame::{CanFrame, CobFunction, NodeId, PdoNum, classify};
use super::host_config::DriveHostConfig;
use super::host_script::{self as script, Step};
use super::nmt::{Heartbeat, NmtCommand, NmtCommandSpecifier, NmtState, Sync};
use super::pdo::{Rpdo1, Tpdo1, Tpdo2};
use super::sdo::{SdoCommand, SdoData, SdoRequest, SdoResponse};
use polyknee_validate::{ConfigError, relation_error};

pub use super::host_events::{DriveEvent, DriveHostError, DriveStatus, FaultKind, HostPhase};

const MS: u64 = 1_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum AfterConfig {
    Enable,
    FaultReset,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Phase {
    Idle,
    Booting { then: AfterConfig },
    Configuring { step: usize, then: AfterConfig },
    Enabling,
    Running,
    ResetLow { cycles: u32 },
    ResetHigh,
    Faulted,
    QuickStopping,
    Disabling,
    Disarming,
    Stopped,
}

/// The motor service's EPOS4 driver core. Calling contract (quinn-proto's `Connection`):
/// - call [`start`](Self::start) once, then [`cycle`](Self::cycle) once per control period
///   from the control loop itself (it also produces the host heartbeat, so a stalled loop
///   silences it and the drive's watchdog acts);
/// - feed every received frame to [`handle_frame`](Self::handle_frame); call
///   [`handle_timeout`](Self::handle_timeout) when [`poll_timeout`](Self::poll_timeout) is due;
/// - after each call drain [`poll_transmit`](Self::poll_transmit) (send in order: RPDO1 before
///   SYNC), then [`poll_event`](Self::poll_event);
/// - `now_ns` never decreases (a smaller value counts as the last one). No I/O, no clock.
#[derive(Debug, Clone)]
pub struct DriveHost {
    pub(super) cfg: DriveHostConfig,
    pub(super) node: NodeId,
    pub(super) host_id: NodeId,
    pub(super) script: Vec<Step>,
    pub(super) phase: Phase,
    pub(super) now_ns: u64,
    pub(super) phase_deadline_ns: Option<u64>,
    pub(super) sdo_deadline_ns: Option<u64>,
    pub(super) drive_hb_deadline_ns: Option<u64>,
    pub(super) last_drive_hb_ns: Option<u64>,
    pub(super) host_hb_on: bool,
    pub(super) host_hb_next_ns: u64,
    /// NMT start sent since the last reset: RPDO1 + SYNC are streamed only then.
    pub(super) nmt_started: bool,
    pub(super) target_rpm: i32,
    pub(super) status: DriveStatus,
    pub(super) fault_reported: bool,
    pub(super) last_fault: Option<(FaultKind, u32)>,
    pub(super) feedback_seen: bool,
    pub(super) synced_last_cycle: bool,
    /// From `start` until Running: a drive found in Fault gets the start-up fault reset.
    pub(super) starting: bool,
    /// Fault-reset edges tried since `start`.
    pub(super) start_resets: u32,
    /// A start-up fault reset began: report it (with TPDO2's 0x603F) when the edge is sent.
    pub(super) announce_start_fault: bool,
    /// Consecutive cycles with controlword 0x000F sent while Enabling.
    pub(super) enable_cycles: u32,
    pub(super) outbox: VecDeque<CanFrame>,
    pub(super) events: VecDeque<DriveEvent>,
    /// The automatic recovery from a link fault during the run.
    pub(super) recovery: crate::host_recovery::LinkRecovery,
}

impl DriveHost {
    /// A host for `cfg` (validated; errors name the field).
    pub fn new(cfg: &DriveHostConfig) -> Result<Self, ConfigError> {
        cfg.validate("")?;
        let id = |f: &str, v: u8| {
            NodeId::new(v).map_err(|_| relation_error("", f, v.to_string(), "1..=127"))
        };
        let node = id("node_id", cfg.node_id)?;
        let host_id = id("host_heartbeat_id", cfg.host_heartbeat_id)?;
        Ok(Self {
            cfg: cfg.clone(),
            node,
            host_id,
            script: script::startup_script(cfg, node),
            phase: Phase::Idle,
            now_ns: 0,
            phase_deadline_ns: None,
            sdo_deadline_ns: None,
            drive_hb_deadline_ns: None,
            last_drive_hb_ns: None,
            host_hb_on: false,
            host_hb_next_ns: 0,
            nmt_started: false,
            target_rpm: 0,
            status: DriveStatus {
                phase: HostPhase::Idle,
                state: None,
                statusword: 0,
                velocity_rpm: 0,
                position_inc: 0,
                torque_permille: 0,
                error_code: 0,
                drive_nmt: None,
                last_feedback_ns: None,
                missed_feedback_cycles: 0,
                target_rpm: 0,
            },
            fault_reported: false,
            last_fault: None,
            feedback_seen: false,
            synced_last_cycle: false,
            starting: false,
            start_resets: 0,
            announce_start_fault: false,
            enable_cycles: 0,
            outbox: VecDeque::new(),
            events: VecDeque::new(),
            recovery: crate::host_recovery::LinkRecovery::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DriveHostConfig {
        &self.cfg
    }

    /// Starts (or restarts) the drive: NMT Reset Communication, then the script. Allowed
    /// when Idle, Stopped or Faulted.
    pub fn start(&mut self, now_ns: u64) -> Result<(), DriveHostError> {
        self.tick(now_ns);
        match self.phase {
            Phase::Idle | Phase::Stopped | Phase::Faulted => {}
            _ => return Err(self.wrong("start")),
        }
        self.fault_reported = false;
        self.starting = true;
        self.start_resets = 0;
        self.announce_start_fault = false;
        self.begin_boot(AfterConfig::Enable);
        Ok(())
    }

    pub(super) fn begin_boot(&mut self, then: AfterConfig) {
        self.host_hb_on = false;
        self.nmt_started = false;
        self.target_rpm = 0;
        self.drive_hb_deadline_ns = None;
        self.last_drive_hb_ns = None;
        self.sdo_deadline_ns = None;
        self.status.drive_nmt = None;
        self.enable_cycles = 0;
        // no answer awaited: a drive that is not enabled ignores it, and its reply is stale
        // for the script (index 0x6040)
        let quick_stop = SdoRequest {
            node: self.node,
            index: 0x6040,
            sub: 0,
            command: SdoCommand::Download(SdoData::u16(Controlword::QUICK_STOP.0)),
        };
        self.outbox.push_back(quick_stop.emit());
        self.send_nmt(NmtCommandSpecifier::ResetCommunication);
        self.set_phase(Phase::Booting { then }, Some(self.cfg.boot_timeout_ms));
    }

    /// Sets the target velocity streamed while Running, motor rpm; clamped to
    /// ±`max_velocity_rpm`, rounded to 1 rpm, NaN/∞ → 0. Returns the value that will be sent.
    /// In any other phase the host sends 0 and the value waits for Running.
    pub fn set_target_rpm(&mut self, rpm: f64) -> i32 {
        let max = f64::from(self.cfg.max_velocity_rpm);
        self.target_rpm = if rpm.is_finite() {
            rpm.clamp(-max, max).round() as i32
        } else {
            0
        };
        self.target_rpm
    }

    /// One control period: RPDO1 (controlword + target) then SYNC while the drive is
    /// started, the host heartbeat when due, and the feedback-liveness check.
    pub fn cycle(&mut self, now_ns: u64) {
        self.handle_timeout(now_ns);
        let cw = match self.phase {
            Phase::Enabling => Some(controlword_toward_enabled(
                self.status.state.unwrap_or(Cia402State::SwitchOnDisabled),
            )),
            Phase::Running => Some(Controlword::ENABLE_OPERATION),
            Phase::ResetLow { cycles } => {
                if cycles + 1 >= 2 {
                    self.phase = Phase::ResetHigh;
                    if std::mem::take(&mut self.announce_start_fault) {
                        self.report_start_fault();
                    }
                } else {
                    self.phase = Phase::ResetLow { cycles: cycles + 1 };
                }
                Some(Controlword::DISABLE_VOLTAGE)
            }
            Phase::ResetHigh => Some(Controlword::FAULT_RESET),
            Phase::Faulted => Some(Controlword::DISABLE_VOLTAGE),
            Phase::QuickStopping => Some(Controlword::QUICK_STOP),
            Phase::Disabling => Some(Controlword::SHUTDOWN),
            _ => None,
        };
        if let Some(cw) = cw.filter(|_| self.nmt_started) {
            if self.synced_last_cycle && !std::mem::take(&mut self.feedback_seen) {
                self.status.missed_feedback_cycles += 1;
            } else {
                self.status.missed_feedback_cycles = 0;
            }
            let target = if self.phase == Phase::Running {
                self.target_rpm
            } else {
                0
            };
            self.status.target_rpm = target;
            let rpdo = Rpdo1 {
                node: self.node,
                controlword: cw,
                target_velocity_rpm: target,
            };
            self.outbox.push_back(rpdo.emit());
            self.outbox.push_back(Sync::default().emit());
            self.synced_last_cycle = true;
            if self.phase == Phase::Enabling && cw == Controlword::ENABLE_OPERATION {
                self.enable_cycles += 1;
            } else {
                self.enable_cycles = 0;
            }
            let missed = self.status.missed_feedback_cycles;
            if missed >= self.cfg.feedback_timeout_cycles
                && matches!(self.phase, Phase::Running | Phase::Enabling)
            {
                let text = format!(
                    "{} sent no TPDO1 for {missed} control cycles; check the bus and that the drive is Operational",
                    self.node
                );
                self.fault(FaultKind::FeedbackLost, missed, text);
            }
        } else {
            self.synced_last_cycle = false;
        }
        if self.host_hb_on && self.now_ns >= self.host_hb_next_ns {
            self.send_host_heartbeat();
        }
    }

    pub(super) fn send_host_heartbeat(&mut self) {
        let hb = Heartbeat {
            node: self.host_id,
            state: NmtState::Operational,
        };
        self.outbox.push_back(hb.emit());
        self.host_hb_next_ns = self.now_ns + u64::from(self.cfg.host_heartbeat_period_ms) * MS;
    }

    /// Emergency stop through the controlword (0x0002, the 0x605A reaction). Re-enable with
    /// [`fault_reset`](Self::fault_reset). Allowed while Enabling or Running.
    pub fn quick_stop(&mut self, now_ns: u64) -> Result<(), DriveHostError> {
        self.tick(now_ns);
        match self.phase {
            Phase::Enabling | Phase::Running => {
                self.target_rpm = 0;
                self.set_phase(Phase::QuickStopping, None);
                Ok(())
            }
            _ => Err(self.wrong("quick_stop")),
        }
    }

    /// The documented fault-reset procedure (docs/HARDWARE.md, drive start-up step 13), allowed when Faulted or
    /// QuickStopping; never called automatically:
    /// 1. after 0x8130/0x8120, a lost or rebooted drive, or a drive that left Operational:
    ///    NMT Reset Communication and the whole start-up script again (the reset restores the
    ///    communication objects, and the drive ignores a fault reset until it);
    /// 2. controlword 0x0000 for 2 cycles, then 0x0080 (rising edge of bit 7) until the
    ///    statusword leaves Fault (→ Switch on disabled), within `enable_timeout_ms`;
    /// 3. the enable sequence to Operation enabled with target 0 rpm; `DriveEvent::Enabled`.
    pub fn fault_reset(&mut self, now_ns: u64) -> Result<(), DriveHostError> {
        self.tick(now_ns);
        if !matches!(self.phase, Phase::Faulted | Phase::QuickStopping) {
            return Err(self.wrong("fault_reset"));
        }
        self.target_rpm = 0;
        self.starting = false;
        self.announce_start_fault = false;
        let comm_lost = match self.last_fault {
            Some((FaultKind::Emcy | FaultKind::DriveFault, code)) => {
                emcy::needs_reset_communication(code as u16)
            }
            Some((k, _)) => matches!(
                k,
                FaultKind::HeartbeatLost
                    | FaultKind::DriveRebooted
                    | FaultKind::FeedbackLost
                    | FaultKind::SdoTimeout
                    | FaultKind::BootTimeout
            ),
            None => false,
        };
        let not_operational = self
            .status
            .drive_nmt
            .is_some_and(|s| s != NmtState::Operational);
        // a start-up that failed never reached NMT start: run it again
        if comm_lost
            || not_operational
            || !self.nmt_started
            || emcy::needs_reset_communication(self.status.error_code)
        {
            self.begin_boot(AfterConfig::FaultReset);
        } else {
            self.set_phase(
                Phase::ResetLow { cycles: 0 },
                Some(self.cfg.enable_timeout_ms),
            );
        }
        self.fault_reported = false;
        Ok(())
    }

    /// Clean shutdown: target 0, Shutdown (0x0006) until Ready to switch on, then disarm the
    /// drive's heartbeat consumer (0x1016:01 = 0, so the host's silence is not a fault), NMT
    /// Stop, host heartbeat off, `ShutdownComplete`. If the drive does not confirm the disable
    /// within `shutdown_timeout_ms`, the consumer stays armed: quick stop (0x0002), NMT Enter
    /// Pre-operational, host heartbeat off (so the drive's watchdog acts),
    /// `ShutdownUnconfirmed`. Keep calling `cycle` until Stopped. Idle/Stopped: no effect.
    pub fn shutdown(&mut self, now_ns: u64) -> Result<(), DriveHostError> {
        self.tick(now_ns);
        self.target_rpm = 0;
        match self.phase {
            Phase::Idle | Phase::Stopped | Phase::Disabling | Phase::Disarming => {}
            Phase::Booting { .. } | Phase::Configuring { .. } => self.finish_shutdown(),
            _ => self.set_phase(Phase::Disabling, Some(self.cfg.shutdown_timeout_ms)),
        }
        Ok(())
    }

    pub(super) fn finish_shutdown(&mut self) {
        self.sdo_deadline_ns = None;
        self.send_nmt(NmtCommandSpecifier::Stop);
        self.host_hb_on = false;
        self.nmt_started = false;
        self.drive_hb_deadline_ns = None;
        self.set_phase(Phase::Stopped, None);
        self.events.push_back(DriveEvent::ShutdownComplete);
    }

    /// Processes one received frame (frames of other nodes and malformed frames are ignored;
    /// a valid frame of the drive's node tells the link recovery the drive answers).
    pub fn handle_frame(&mut self, now_ns: u64, frame: &CanFrame) {
        self.handle_timeout(now_ns);
        match classify(frame.id()) {
            CobFunction::SdoTx(n) if n == self.node => {
                if let Ok(r) = SdoResponse::parse(frame) {
                    self.recovery.on_drive_frame();
                    self.on_sdo_response(r);
                }
            }
            CobFunction::Heartbeat(n) if n == self.node => {
                if let Ok(hb) = Heartbeat::parse(frame) {
                    self.recovery.on_drive_frame();
                    self.on_drive_heartbeat(hb.state);
                }
            }
            CobFunction::Emcy(n) if n == self.node => {
                if let Ok(e) = Emcy::parse(frame) {
                    self.recovery.on_drive_frame();
                    self.on_emcy(e);
                }
            }
            CobFunction::Tpdo(PdoNum::P1, n) if n == self.node => {
                if let Ok(t) = Tpdo1::parse(frame, self.node) {
                    self.recovery.on_drive_frame();
                    self.on_tpdo1(t);
                }
            }
            CobFunction::Tpdo(PdoNum::P2, n) if n == self.node => {
                if let Ok(t) = Tpdo2::parse(frame, self.node) {
                    self.recovery.on_drive_frame();
                    self.status.position_inc = t.position_actual_inc;
                    self.status.torque_permille = t.torque_actual_permille;
                    self.status.error_code = t.error_code;
                }
            }
            _ => {}
        }
    }

    /// Runs the timers due at `now_ns`: SDO and boot-up timeouts, the drive heartbeat, the
    /// enable / fault-reset / shutdown deadlines.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        self.tick(now_ns);
        let now = self.now_ns;
        if self.sdo_deadline_ns.is_some_and(|t| now >= t) {
            self.sdo_deadline_ns = None;
            self.on_sdo_timeout();
        }
        if self.drive_hb_deadline_ns.is_some_and(|t| now >= t) {
            self.drive_hb_deadline_ns = None;
            let silent_ms = self.last_drive_hb_ns.map_or(0, |t| (now - t) / MS);
            self.events
                .push_back(DriveEvent::HeartbeatLost { silent_ms });
            if self.is_active() {
                let text = format!(
                    "{} heartbeat lost: silent for {silent_ms} ms (timeout {} ms); check the bus and the drive's power",
                    self.node, self.cfg.drive_heartbeat_timeout_ms
                );
                self.fault(FaultKind::HeartbeatLost, silent_ms as u32, text);
            }
        }
        if self.phase_deadline_ns.is_some_and(|t| now >= t) {
            self.phase_deadline_ns = None;
            self.on_phase_deadline();
        }
        self.recover_link(now);
    }

    /// A link fault during the run, the drive heard again: the reset that ends it (see
    /// [`crate::host_recovery`]).
    fn recover_link(&mut self, now_ns: u64) {
        let allowed = if self.cfg.reset_fault_at_start {
            self.cfg.link_recovery_attempts
        } else {
            0
        };
        if !self.recovery.due(self.phase == Phase::Faulted, allowed) {
            return;
        }
        if self.fault_reset(now_ns).is_ok() {
            let attempt = self.recovery.on_reset();
            self.events.push_back(DriveEvent::LinkRecovering {
                attempt,
                of: allowed,
            });
        }
    }

    /// The next frame to send.
    pub fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.outbox.pop_front()
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<DriveEvent> {
        self.events.pop_front()
    }

    /// When [`handle_timeout`](Self::handle_timeout) must next be called, ns (the control
    /// period is the caller's: `cycle` is not a timer).
    pub fn poll_timeout(&self) -> Option<u64> {
        [
            self.sdo_deadline_ns,
            self.drive_hb_deadline_ns,
            self.phase_deadline_ns,
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// What the host knows about the drive.
    pub fn status(&self) -> DriveStatus {
        self.status
    }

    /// The phase.
    pub fn phase(&self) -> HostPhase {
        self.status.phase
    }

    pub(super) fn tick(&mut self, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
    }

    pub(super) fn wrong(&self, call: &'static str) -> DriveHostError {
        DriveHostError::WrongPhase {
            call,
            phase: self.status.phase,
        }
    }

    pub(super) fn is_active(&self) -> bool {
        matches!(
            self.phase,
            Phase::Enabling
                | Phase::Running
                | Phase::ResetLow { .. }
                | Phase::ResetHigh
                | Phase::QuickStopping
        )
    }

    pub(super) fn set_phase(&mut self, phase: Phase, deadline_ms: Option<u32>) {
        self.phase = phase;
        self.phase_deadline_ns = deadline_ms.map(|ms| self.now_ns + u64::from(ms) * MS);
        self.status.phase = match phase {
            Phase::Idle => HostPhase::Idle,
            Phase::Booting { .. } => HostPhase::Booting,
            Phase::Configuring { .. } => HostPhase::Configuring,
            Phase::Enabling => HostPhase::Enabling,
            Phase::Running => HostPhase::Running,
            Phase::ResetLow { .. } | Phase::ResetHigh => HostPhase::FaultResetting,
            Phase::Faulted => HostPhase::Faulted,
            Phase::QuickStopping => HostPhase::QuickStopping,
            Phase::Disabling | Phase::Disarming => HostPhase::ShuttingDown,
            Phase::Stopped => HostPhase::Stopped,
        };
    }

    pub(super) fn send_nmt(&mut self, cs: NmtCommandSpecifier) {
        self.outbox.push_back(NmtCommand::to(cs, self.node).emit());
    }
}
