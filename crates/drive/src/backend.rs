//! The drive. The model-level motor is here; the EPOS4 over CANopen implements the same trait.

use polyknee_common::hydraulics::{MotorConfig, MotorModel};

/// What the drive reports after one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveReport {
    /// Speed at the start of the period, rpm.
    pub speed_start_rpm: f64,
    /// Speed at the end of the period, rpm.
    pub speed_rpm: f64,
    /// Drive fault code (0 = none): the EPOS4's 0x603F error code when it has one.
    pub fault_code: u32,
    /// The drive's own state as a `msg::drive_state` code (RUNNING = power stage enabled,
    /// DISABLED, FAULT), `None` when the backend has no separate drive (the model motor).
    pub drive_state: Option<u32>,
}

/// A motor drive that follows a speed command.
pub trait MotorBackend {
    /// Applies `speed_rpm` (enabled) or switches the power stage off for the period of `dt_s`
    /// seconds that starts at `now_ns` (virtual time in lockstep). Returns at once: the report,
    /// or `None` when the drive's answer is still to come (lockstep over CAN: the TPDO of the
    /// SYNC just sent), to be taken with [`MotorBackend::poll_answer`].
    fn apply(
        &mut self,
        now_ns: u64,
        speed_rpm: f64,
        enabled: bool,
        dt_s: f64,
    ) -> Option<DriveReport>;
    /// The report of the period [`MotorBackend::apply`] left awaiting, once its answer came (or
    /// the backend gave up waiting for it); takes what arrived, never blocks. Default: none is
    /// ever awaited.
    fn poll_answer(&mut self) -> Option<DriveReport> {
        None
    }
    /// Waits up to `timeout` for the drive's link to have something to read (I/O: only a
    /// runner calls it, while an answer is awaited). Default: returns at once.
    fn wait_link(&self, _timeout: std::time::Duration) {}
    /// Keeps the drive alive while no run is going (hold cycles, heartbeat); default: nothing.
    fn idle(&mut self, _now_ns: u64) {}
    /// Lockstep: each period waits for the drive's answer; default: nothing to change.
    fn set_lockstep(&mut self, _on: bool) {}
    /// The run started at `start_ns` (clock ns, tick 0); default: nothing (a CAN link with
    /// injected faults times its windows from it).
    fn start_run(&mut self, _start_ns: u64) {}
    /// Leaves the drive safe at the end (disable, stop); default: nothing.
    fn shutdown(&mut self) {}
}

/// The model-level motor: the drive's velocity loop, speed and acceleration limits
/// (see [`MotorModel`]).
#[derive(Debug, Clone)]
pub struct SimMotor {
    model: MotorModel,
    substep_s: f64,
}

impl SimMotor {
    /// A simulated motor integrated with substeps of at most `substep_s`.
    pub fn new(cfg: &MotorConfig, substep_s: f64) -> Self {
        Self {
            model: MotorModel::new(cfg),
            substep_s,
        }
    }
}

impl MotorBackend for SimMotor {
    fn apply(
        &mut self,
        _now_ns: u64,
        speed_rpm: f64,
        enabled: bool,
        dt_s: f64,
    ) -> Option<DriveReport> {
        let start = self.model.speed_rpm();
        // disabled: no torque; the EHA's hydraulic lock stops the pump, modelled as a zero command
        let cmd = if enabled { speed_rpm } else { 0.0 };
        self.model.advance(cmd, dt_s, self.substep_s);
        Some(DriveReport {
            speed_start_rpm: start,
            speed_rpm: self.model.speed_rpm(),
            fault_code: 0,
            drive_state: None,
        })
    }
}
