//! [`DriveHost`]'s reactions to frames and timers: the SDO client running the start-up
//! script, heartbeat, EMCY and TPDO handling, phase deadlines and fault reporting.

use super::cia402::{Cia402State, Controlword};
use super::emcy::{self, Emcy, ErrorReaction};
use super::host::{AfterConfig, DriveEvent, DriveHost, FaultKind, Phase};
use super::host_script::{self as script, StepKind};
use super::nmt::{NmtCommandSpecifier, NmtState, Sync};
use super::pdo::{Rpdo1, Tpdo1};
use super::sdo::{SdoCommand, SdoData, SdoReply, SdoRequest, SdoResponse};

const MS: u64 = 1_000_000;

impl DriveHost {
    /// Reports a fault once and, if the drive was in use, goes to Faulted.
    pub(super) fn fault(&mut self, kind: FaultKind, code: u32, text: String) {
        self.last_fault = Some((kind, code));
        self.fault_reported = true;
        self.recovery.on_fault(kind, code);
        self.events
            .push_back(DriveEvent::Fault { kind, code, text });
        self.target_rpm = 0;
        match self.phase {
            Phase::Disabling | Phase::Disarming | Phase::Stopped | Phase::Idle => {}
            _ => self.set_phase(Phase::Faulted, None),
        }
    }

    pub(super) fn on_phase_deadline(&mut self) {
        match self.phase {
            Phase::Booting { .. } => {
                let text = format!(
                    "{} sent no boot-up within {} ms after NMT Reset Communication; check power, wiring, the bit rate (1 Mbit/s) and node_id",
                    self.node, self.cfg.boot_timeout_ms
                );
                self.fault(FaultKind::BootTimeout, 0, text);
            }
            Phase::Enabling => {
                let state = self
                    .status
                    .state
                    .map_or("unknown".to_string(), |s| s.to_string());
                let text = format!(
                    "{} did not reach operation enabled within {} ms (state {state}, statusword 0x{:04X})",
                    self.node, self.cfg.enable_timeout_ms, self.status.statusword
                );
                self.fault(
                    FaultKind::EnableTimeout,
                    u32::from(self.status.statusword),
                    text,
                );
            }
            Phase::ResetLow { .. } | Phase::ResetHigh if self.starting => {
                self.begin_start_reset();
            }
            Phase::ResetLow { .. } | Phase::ResetHigh => {
                let code = self.status.error_code;
                let text = format!(
                    "{} stayed in fault after the fault reset (error 0x{code:04X}: {}); remove the cause first",
                    self.node,
                    emcy::describe(code)
                );
                self.fault(FaultKind::FaultResetRefused, u32::from(code), text);
            }
            Phase::Disabling if self.nmt_started => self.unconfirmed_disable(),
            Phase::Disabling => self.begin_disarm(), // never NMT started: nothing enabled
            _ => {}
        }
    }

    /// Start-up found the drive in Fault: one more fault-reset edge, or give up after
    /// `fault_reset_attempts`.
    pub(super) fn begin_start_reset(&mut self) {
        if self.start_resets >= self.cfg.fault_reset_attempts {
            let code = self.status.error_code;
            let text = format!(
                "{} was in fault at start-up and stayed in fault after {} fault resets (statusword 0x{:04X}, error 0x{code:04X}: {}); remove the cause, then restart the motor service, or power-cycle the drive",
                self.node,
                self.start_resets,
                self.status.statusword,
                emcy::describe(code)
            );
            self.starting = false;
            self.fault(FaultKind::FaultResetRefused, u32::from(code), text);
            return;
        }
        self.start_resets += 1;
        self.announce_start_fault = true;
        self.set_phase(
            Phase::ResetLow { cycles: 0 },
            Some(self.cfg.enable_timeout_ms),
        );
    }

    /// Reports the start-up fault reset with the error code TPDO2 brought meanwhile.
    pub(super) fn report_start_fault(&mut self) {
        let code = self.status.error_code;
        let text = format!(
            "{} is in fault at start-up (error 0x{code:04X}: {}); fault reset {}/{} (drive.reset_fault_at_start), then enabling at 0 rpm",
            self.node,
            emcy::describe(code),
            self.start_resets,
            self.cfg.fault_reset_attempts
        );
        self.events.push_back(DriveEvent::FaultResetAtStart {
            code,
            attempt: self.start_resets,
            text,
        });
    }

    /// The drive did not confirm the disable: quick stop, NMT Enter Pre-operational, host
    /// heartbeat off, its heartbeat consumer left armed.
    pub(super) fn unconfirmed_disable(&mut self) {
        let state = self
            .status
            .state
            .map_or("unknown".to_string(), |s| s.to_string());
        let rpdo = Rpdo1 {
            node: self.node,
            controlword: Controlword::QUICK_STOP,
            target_velocity_rpm: 0,
        };
        self.outbox.push_back(rpdo.emit());
        self.outbox.push_back(Sync::default().emit());
        self.status.target_rpm = 0;
        self.send_nmt(NmtCommandSpecifier::EnterPreOperational);
        self.sdo_deadline_ns = None;
        self.host_hb_on = false;
        self.nmt_started = false;
        self.drive_hb_deadline_ns = None;
        self.set_phase(Phase::Stopped, None);
        let text = format!(
            "{} did not confirm the disable within {} ms (state {state}, statusword 0x{:04X}): sent quick stop (controlword 0x0002) and NMT Enter Pre-operational; its heartbeat consumer 0x1016 stays armed, so it faults when the host heartbeat stops. Check the drive is disabled before touching the joint",
            self.node, self.cfg.shutdown_timeout_ms, self.status.statusword
        );
        self.events
            .push_back(DriveEvent::ShutdownUnconfirmed { text });
    }

    pub(super) fn on_drive_heartbeat(&mut self, state: NmtState) {
        let now = self.now_ns;
        if state == NmtState::BootUp {
            self.drive_hb_deadline_ns = None;
            self.status.drive_nmt = Some(NmtState::PreOperational);
            match self.phase {
                Phase::Booting { then } => self.next_step(0, then),
                Phase::Idle | Phase::Stopped => {}
                _ => {
                    let text = format!(
                        "{} sent a boot-up while in use: it was reset or power-cycled; call fault_reset to run the start-up script again",
                        self.node
                    );
                    self.fault(FaultKind::DriveRebooted, 0, text);
                }
            }
            return;
        }
        self.status.drive_nmt = Some(state);
        self.last_drive_hb_ns = Some(now);
        if matches!(self.phase, Phase::Idle | Phase::Stopped) {
            return; // not monitoring a drive we are not using
        }
        self.drive_hb_deadline_ns = Some(now + u64::from(self.cfg.drive_heartbeat_timeout_ms) * MS);
    }

    pub(super) fn on_emcy(&mut self, e: Emcy) {
        if e.error_code == 0 {
            return; // error reset
        }
        let text = format!(
            "{} EMCY 0x{:04X}: {} (error register 0x{:02X})",
            self.node,
            e.error_code,
            e.text(),
            e.error_register
        );
        if emcy::reaction(e.error_code) == ErrorReaction::Warning {
            self.events.push_back(DriveEvent::Warning {
                code: e.error_code,
                text,
            });
            return;
        }
        self.status.error_code = e.error_code;
        if matches!(
            self.phase,
            Phase::Booting { .. } | Phase::Configuring { .. }
        ) {
            // report, but let the script finish: enabling then finds the drive in Fault
            self.last_fault = Some((FaultKind::Emcy, u32::from(e.error_code)));
            self.recovery
                .on_fault(FaultKind::Emcy, u32::from(e.error_code));
            self.events.push_back(DriveEvent::Fault {
                kind: FaultKind::Emcy,
                code: u32::from(e.error_code),
                text,
            });
            return;
        }
        self.fault(FaultKind::Emcy, u32::from(e.error_code), text);
    }

    pub(super) fn on_tpdo1(&mut self, t: Tpdo1) {
        self.feedback_seen = true;
        self.status.statusword = t.statusword.0;
        self.status.velocity_rpm = t.velocity_actual_rpm;
        self.status.last_feedback_ns = Some(self.now_ns);
        let state = t.statusword.state();
        self.status.state = state;
        let is_fault = matches!(
            state,
            Some(Cia402State::Fault | Cia402State::FaultReactionActive)
        );
        match self.phase {
            Phase::Enabling
                if state == Some(Cia402State::Fault)
                    && self.starting
                    && self.cfg.reset_fault_at_start =>
            {
                self.begin_start_reset();
            }
            // Fault reaction active: let it end in Fault (the enable timeout bounds it)
            Phase::Enabling if is_fault && self.starting && self.cfg.reset_fault_at_start => {}
            Phase::Enabling | Phase::Running if is_fault => {
                if !self.fault_reported {
                    let code = self.status.error_code;
                    let hint = if self.starting {
                        "; drive.reset_fault_at_start is off: remove the cause and reset it (EPOS Studio or a power cycle), or set it to true"
                    } else {
                        ""
                    };
                    let text = format!(
                        "{} is in fault (statusword 0x{:04X}, error 0x{code:04X}: {}){hint}",
                        self.node,
                        t.statusword.0,
                        emcy::describe(code)
                    );
                    self.fault(FaultKind::DriveFault, u32::from(code), text);
                } else {
                    self.set_phase(Phase::Faulted, None);
                }
            }
            Phase::Enabling
                if state == Some(Cia402State::OperationEnabled) && self.enable_cycles >= 2 =>
            {
                self.starting = false;
                self.set_phase(Phase::Running, None);
                self.events.push_back(DriveEvent::Enabled);
                if let Some(attempts) = self.recovery.on_enabled() {
                    self.events
                        .push_back(DriveEvent::LinkRecovered { attempts });
                }
            }
            Phase::Running if state != Some(Cia402State::OperationEnabled) => {
                let now = state.map_or("an undecodable state".to_string(), |s| s.to_string());
                let text = format!(
                    "{} left operation enabled by itself: now {now} (statusword 0x{:04X})",
                    self.node, t.statusword.0
                );
                self.fault(FaultKind::UnexpectedState, u32::from(t.statusword.0), text);
            }
            Phase::ResetHigh if !is_fault && state.is_some() => {
                self.set_phase(Phase::Enabling, Some(self.cfg.enable_timeout_ms));
            }
            Phase::Disabling
                if matches!(
                    state,
                    Some(
                        Cia402State::ReadyToSwitchOn
                            | Cia402State::SwitchOnDisabled
                            | Cia402State::Fault
                            | Cia402State::NotReadyToSwitchOn
                    )
                ) =>
            {
                self.begin_disarm();
            }
            _ => {}
        }
    }

    pub(super) fn begin_disarm(&mut self) {
        self.set_phase(Phase::Disarming, None);
        let req = SdoRequest {
            node: self.node,
            index: 0x1016,
            sub: 1,
            command: SdoCommand::Download(SdoData::u32(0)),
        };
        self.send_sdo(req);
    }

    pub(super) fn send_sdo(&mut self, req: SdoRequest) {
        self.outbox.push_back(req.emit());
        self.sdo_deadline_ns = Some(self.now_ns + u64::from(self.cfg.sdo_timeout_ms) * MS);
    }

    /// Sends step `i` of the script, or finishes configuration.
    pub(super) fn next_step(&mut self, i: usize, then: AfterConfig) {
        let Some(step) = self.script.get(i).copied() else {
            return self.configured(then);
        };
        self.set_phase(Phase::Configuring { step: i, then }, None);
        let command = match step.kind {
            StepKind::Write(d) => SdoCommand::Download(d),
            StepKind::Expect(_) | StepKind::ExpectBits(_) => SdoCommand::Upload,
        };
        self.send_sdo(SdoRequest {
            node: self.node,
            index: step.index,
            sub: step.sub,
            command,
        });
    }

    pub(super) fn configured(&mut self, then: AfterConfig) {
        // host heartbeat before NMT start and enabling, so that the drive's consumer arms
        self.host_hb_on = true;
        self.send_host_heartbeat();
        self.send_nmt(NmtCommandSpecifier::Start);
        self.nmt_started = true;
        self.synced_last_cycle = false;
        self.feedback_seen = false;
        self.status.missed_feedback_cycles = 0;
        self.status.state = None;
        match then {
            AfterConfig::Enable => {
                self.set_phase(Phase::Enabling, Some(self.cfg.enable_timeout_ms))
            }
            AfterConfig::FaultReset => self.set_phase(
                Phase::ResetLow { cycles: 0 },
                Some(self.cfg.enable_timeout_ms),
            ),
        }
        self.events.push_back(DriveEvent::Configured);
    }

    pub(super) fn on_sdo_response(&mut self, r: SdoResponse) {
        match self.phase {
            Phase::Configuring { step, then } => {
                let Some(s) = self.script.get(step).copied() else {
                    return;
                };
                if (r.index, r.sub) != (s.index, s.sub) {
                    return; // a stale answer
                }
                self.sdo_deadline_ns = None;
                let result = match (r.reply, s.kind) {
                    (SdoReply::Abort(a), _) => Err((
                        FaultKind::SdoAbort,
                        a.0,
                        script::abort_text(self.node, &s, a),
                    )),
                    (SdoReply::DownloadAck, StepKind::Write(_)) => Ok(()),
                    (SdoReply::Upload(d), StepKind::Expect(v)) if d.raw() == v => Ok(()),
                    (SdoReply::Upload(d), StepKind::ExpectBits(b)) if d.raw() & b == b => Ok(()),
                    (SdoReply::Upload(d), _) => Err((
                        FaultKind::Identity,
                        d.raw(),
                        script::mismatch_text(self.node, &s, d.raw()),
                    )),
                    (SdoReply::DownloadAck, _) => Err((
                        FaultKind::Identity,
                        0,
                        script::mismatch_text(self.node, &s, 0),
                    )),
                };
                match result {
                    Ok(()) => self.next_step(step + 1, then),
                    Err((kind, code, text)) => self.fault(kind, code, text),
                }
            }
            Phase::Disarming if (r.index, r.sub) == (0x1016, 1) => self.finish_shutdown(),
            _ => {}
        }
    }

    pub(super) fn on_sdo_timeout(&mut self) {
        match self.phase {
            Phase::Configuring { step, .. } => {
                let (index, sub, name) = self
                    .script
                    .get(step)
                    .map_or((0, 0, "?"), |s| (s.index, s.sub, s.name));
                let text =
                    script::timeout_text(self.node, index, sub, name, self.cfg.sdo_timeout_ms);
                self.fault(
                    FaultKind::SdoTimeout,
                    u32::from(index) << 8 | u32::from(sub),
                    text,
                );
            }
            Phase::Disarming => self.finish_shutdown(),
            _ => {}
        }
    }
}
