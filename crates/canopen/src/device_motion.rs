//! The simulated drive's CiA 402 side: controlword evaluation, the quick-stop and
//! fault-reaction ramps, device errors with their reactions, CSV velocity following and the
//! RPDO timeout (0x8250).
//!
//! Modelled choices ([I], to check on hardware, docs/HARDWARE.md, open points):
//! - A device error ends in Fault after its reaction (the EPOS4 error table's "recovery: fault
//!   reset"); for communication errors the reaction is 0x6007: 0 = EMCY only, 1 = the 0x605E
//!   reaction, 2 = power off at once, 3 = quick-stop ramp (0x6085). The 0x605E reaction is
//!   0 = power off, 1 = slow-down ramp (0x6084), 2 = quick-stop ramp (0x6085).
//! - Shutdown / Disable operation from Operation enabled stop the command at once (0x605B /
//!   0x605C slow-down ramps are not modelled).
//! - Only CSV (mode 9) produces a velocity command; other modes command 0 rpm.

use super::cia402::{Cia402State, Controlword, Statusword, device_next_state, quick_stop_holds};
use super::device::{DeviceEvent, DriveDevice, Ramp};
use super::emcy::{self, Emcy, ErrorReaction};
use super::nmt::NmtState;

/// Modes of operation value of Cyclic Synchronous Velocity.
pub(crate) const MODE_CSV: i64 = 9;

impl DriveDevice {
    /// The velocity command the drive's velocity loop follows at `now_ns`, motor rpm: the
    /// applied target 0x60FF clamped to ±min(0x6080, 0x3003:03) in Operation enabled and CSV;
    /// a linear ramp to 0 during a quick stop or fault reaction; 0 otherwise. `now_ns` may be
    /// later than the last `handle_*` call (the ramp is evaluated at `now_ns`).
    pub fn velocity_command_rpm(&self, now_ns: u64) -> f64 {
        if let Some(r) = &self.ramp {
            return r.value(now_ns.max(self.now_ns));
        }
        self.following_command_rpm()
    }

    fn following_command_rpm(&self) -> f64 {
        if self.state != Cia402State::OperationEnabled || self.od.value(0x6060, 0) != MODE_CSV {
            return 0.0;
        }
        let limit = self.velocity_limit_rpm();
        (self.od.value(0x60FF, 0) as f64).clamp(-limit, limit)
    }

    fn velocity_limit_rpm(&self) -> f64 {
        self.od.value(0x6080, 0).min(self.od.value(0x3003, 3)) as f64
    }

    pub(crate) fn statusword_bits(&self) -> u16 {
        use Cia402State as S;
        let mut w = Statusword::pattern(self.state) | Statusword::REMOTE;
        if matches!(
            self.state,
            S::SwitchedOn | S::OperationEnabled | S::QuickStopActive | S::FaultReactionActive
        ) {
            w |= Statusword::VOLTAGE_ENABLED;
        }
        if self.warning {
            w |= Statusword::WARNING;
        }
        if self.state == S::OperationEnabled && self.od.value(0x6060, 0) == MODE_CSV {
            w |= Statusword::FOLLOWING;
            if (self.od.value(0x60FF, 0) as f64).abs() > self.velocity_limit_rpm() {
                w |= Statusword::INTERNAL_LIMIT;
            }
        }
        w
    }

    /// Live values for objects the drive computes; the stored value otherwise.
    pub(crate) fn object_raw(&self, index: u16, sub: u8) -> u32 {
        match (index, sub) {
            (0x6041, 0) => u32::from(self.statusword_bits()),
            (0x603F, 0) => u32::from(self.error_code),
            (0x1001, 0) => u32::from(self.error_register),
            (0x1003, 0) => self.history.len() as u32,
            (0x1003, s @ 1..=5) => self.history.get(usize::from(s) - 1).copied().unwrap_or(0),
            (0x606C, 0) => self.actual_velocity_rpm.round().clamp(-1e9, 1e9) as i32 as u32,
            (0x6064, 0) => self.actual_position_inc as u32,
            (0x6077, 0) => u32::from(self.actual_torque_permille as u16),
            _ => self.od.raw(index, sub),
        }
    }

    /// Evaluates a controlword (from an RPDO at SYNC, an event RPDO or an SDO write).
    pub(crate) fn apply_controlword(&mut self, cw: Controlword) {
        let edge = cw.fault_reset_bit() && !self.last_cw.fault_reset_bit();
        self.last_cw = cw;
        self.od.set(0x6040, 0, u32::from(cw.0));
        let qso = self.od.value(0x605A, 0) as i16;
        let from = self.state;
        let to = device_next_state(from, cw, edge, !self.reset_comm_required, qso);
        if to == from {
            return;
        }
        let now = self.now_ns;
        match (from, to) {
            (Cia402State::Fault, Cia402State::SwitchOnDisabled) => {
                // transition 15: the error is acknowledged; CiA 301 "error reset" EMCY
                self.error_code = 0;
                self.error_register = 0;
                self.send_emcy(0);
            }
            (Cia402State::OperationEnabled, Cia402State::QuickStopActive) => {
                let decel = match qso {
                    1 | 5 => self.od.value(0x6084, 0),
                    _ => self.od.value(0x6085, 0),
                } as f64;
                let then = if quick_stop_holds(qso) {
                    Cia402State::QuickStopActive
                } else {
                    Cia402State::SwitchOnDisabled
                };
                self.ramp = Some(Ramp {
                    start_ns: now,
                    start_rpm: self.following_command_rpm(),
                    decel_rpm_per_s: decel.max(1.0),
                    then,
                });
            }
            (_, Cia402State::OperationEnabled) => {
                self.ramp = None;
                self.last_rpdo_ns = Some(now); // the RPDO timeout starts now
            }
            _ => self.ramp = None,
        }
        self.set_state(to);
    }

    pub(crate) fn send_emcy(&mut self, code: u16) {
        if self.nmt == NmtState::Stopped {
            return; // EMCY is not produced in Stopped
        }
        let frame = Emcy {
            node: self.node,
            error_code: code,
            error_register: if code == 0 {
                0
            } else {
                emcy::register_for(code)
            },
            vendor: [0; 5],
        }
        .emit();
        self.outbox.push_back(frame);
        self.events.push_back(DeviceEvent::Emcy { code });
    }

    /// A device error: EMCY, 0x603F/0x1001/0x1003, then the reaction of its class.
    pub(crate) fn raise_error(&mut self, code: u16) {
        let now = self.now_ns;
        let reaction = emcy::reaction(code);
        let abort_option = self.od.value(0x6007, 0);
        if self.history.len() == 5 {
            self.history.pop_back();
        }
        self.history.push_front(u32::from(code));
        self.send_emcy(code);
        if reaction == ErrorReaction::Warning {
            self.warning = true;
            return;
        }
        if reaction == ErrorReaction::AbortConnectionOption && abort_option == 0 {
            return;
        }
        self.error_code = code;
        self.error_register = emcy::register_for(code);
        if matches!(
            self.state,
            Cia402State::Fault | Cia402State::FaultReactionActive
        ) {
            return;
        }
        let quick = self.od.value(0x6085, 0) as f64;
        let slow = self.od.value(0x6084, 0) as f64;
        let by_605e = match self.od.value(0x605E, 0) {
            1 => slow,
            2 => quick,
            _ => f64::INFINITY,
        };
        let decel = match (reaction, abort_option) {
            (ErrorReaction::FaultReactionOption, _) | (ErrorReaction::AbortConnectionOption, 1) => {
                by_605e
            }
            (ErrorReaction::AbortConnectionOption, 3) => quick,
            _ => f64::INFINITY,
        };
        let start_rpm = self.velocity_command_rpm(now);
        if decel.is_finite() && start_rpm != 0.0 {
            self.ramp = Some(Ramp {
                start_ns: now,
                start_rpm,
                decel_rpm_per_s: decel.max(1.0),
                then: Cia402State::Fault,
            });
            self.set_state(Cia402State::FaultReactionActive);
        } else {
            self.ramp = None;
            self.set_state(Cia402State::FaultReactionActive);
            self.set_state(Cia402State::Fault); // transition 14 at once
        }
    }

    pub(crate) fn rpdo_deadline_ns(&self) -> Option<u64> {
        if self.state != Cia402State::OperationEnabled || self.od.value(0x6060, 0) != MODE_CSV {
            return None;
        }
        let value = self.od.value(0x60C2, 1) as u64;
        let exp = self.od.value(0x60C2, 2); // -3 → ms, -4 → 100 µs
        let unit_ns = if exp == -4 { 100_000 } else { 1_000_000 };
        let period_ns = value * unit_ns;
        if period_ns == 0 {
            return None; // 0x60C2 = 0: no RPDO timeout (factory)
        }
        let last = self.last_rpdo_ns?;
        Some(last + period_ns * u64::from(self.cfg.rpdo_timeout_periods))
    }

    /// Ramp ends and the RPDO timeout.
    pub(crate) fn motion_timers(&mut self) {
        let now = self.now_ns;
        if let Some(r) = self.ramp
            && now >= r.end_ns()
        {
            self.ramp = None;
            self.set_state(r.then);
        }
        if self.rpdo_deadline_ns().is_some_and(|t| now >= t) {
            self.last_rpdo_ns = None;
            self.raise_error(emcy::codes::RPDO_TIMEOUT);
        }
    }
}
