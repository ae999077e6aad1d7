//! Guard + drive for one period. No I/O (the backend may do I/O; the simulated one does not).

use polyknee_common::msg::{Header, MotorCommand, MotorState};

use crate::backend::{DriveReport, MotorBackend};
use crate::guard::{Guarded, MotorGuard};

/// The motor service's core.
#[derive(Debug, Clone)]
pub struct MotorCore<B> {
    /// The guard (its counters are public).
    pub guard: MotorGuard,
    backend: B,
    /// The period waiting for its drive's answer: its tick and the guard's decision.
    awaiting: Option<(u64, Guarded)>,
}

/// The state `MotorState` reports: the drive's own when it has one (a fault, or a power stage
/// that is off, wins over the guard's intent); while the drive is enabled the guard's RUNNING
/// or HOLDING (a guard DISABLED is a hold at 0 rpm on an enabled drive).
fn merged_state(guard: u32, drive: Option<u32>, fault_code: u32) -> u32 {
    use polyknee_common::msg::drive_state::{DISABLED, FAULT, HOLDING, RUNNING};
    match drive {
        Some(FAULT) => FAULT,
        Some(RUNNING) if guard == DISABLED => HOLDING,
        Some(RUNNING) => guard,
        Some(_) => DISABLED,
        None if fault_code != 0 => FAULT,
        None => guard,
    }
}

/// The [`motor_sensing`](polyknee_common::msg::motor_sensing) bits of what `r` carries.
fn sensing_bits(r: &DriveReport) -> u32 {
    use polyknee_common::msg::motor_sensing::{POSITION, TORQUE};
    let position = if r.position_inc.is_some() {
        POSITION
    } else {
        0
    };
    let torque = if r.torque_mnm.is_some() { TORQUE } else { 0 };
    position | torque
}

impl<B: MotorBackend> MotorCore<B> {
    /// Core over `backend` with the guard of the profile's `[safety]`.
    pub fn new(backend: B, safety: &polyknee_common::profile::SafetyConfig) -> Self {
        Self {
            guard: MotorGuard::new(safety),
            backend,
            awaiting: None,
        }
    }

    /// Applies `cmd` (or a hold if `None`: stale) for the `dt_s` starting at `now_ns`, with the
    /// freshest measured `knee_deg` for the range-of-motion guard; stamped with `tick`. Blocks
    /// on nothing: with a drive whose answer is still to come this returns `None` and the
    /// state comes from [`MotorCore::poll_period`].
    pub fn period(
        &mut self,
        tick: u64,
        now_ns: u64,
        cmd: Option<&MotorCommand>,
        knee_deg: Option<f64>,
        dt_s: f64,
    ) -> Option<MotorState> {
        let g = self.guard.check(cmd, knee_deg, dt_s);
        match self.backend.apply(now_ns, g.speed_rpm, g.enabled, dt_s) {
            Some(r) => Some(self.finish(tick, &g, &r)),
            None => {
                self.awaiting = Some((tick, g));
                None
            }
        }
    }

    /// The state of the period [`MotorCore::period`] left awaiting its drive's answer, once it
    /// came.
    pub fn poll_period(&mut self) -> Option<MotorState> {
        let (tick, g) = self.awaiting?;
        let r = self.backend.poll_answer()?;
        self.awaiting = None;
        Some(self.finish(tick, &g, &r))
    }

    /// Whether a period waits for its drive's answer.
    pub fn awaiting(&self) -> bool {
        self.awaiting.is_some()
    }

    /// The drive.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The drive, to change.
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// Waits up to `timeout` for the drive's link (I/O, for a runner; see
    /// [`MotorBackend::wait_link`]).
    pub fn wait_link(&self, timeout: std::time::Duration) {
        self.backend.wait_link(timeout);
    }

    fn finish(&mut self, tick: u64, g: &Guarded, r: &DriveReport) -> MotorState {
        // a drive that is not enabled (a fault, a re-enable in progress) stands: the guard's
        // ramp starts from 0 rpm again, not from the speed it would have applied meanwhile
        if r.drive_state
            .is_some_and(|s| s != polyknee_common::msg::drive_state::RUNNING)
        {
            self.guard.restart_ramp();
        }
        MotorState {
            header: Header {
                tick,
                ..Header::default()
            },
            speed_start_rpm: r.speed_start_rpm,
            speed_rpm: r.speed_rpm,
            applied_rpm: g.speed_rpm,
            drive_state: merged_state(g.drive_state, r.drive_state, r.fault_code),
            fault_code: r.fault_code,
            position_inc: r.position_inc.unwrap_or(0),
            sensing: sensing_bits(r),
            torque_mnm: r.torque_mnm.unwrap_or(0.0),
            rejected_commands: self.guard.rejected,
            stale_holds: self.guard.stale_holds + self.guard.rom_holds,
        }
    }

    /// The run started at `start_ns` (see [`MotorBackend::start_run`]).
    pub fn start_run(&mut self, start_ns: u64) {
        self.backend.start_run(start_ns);
    }

    /// Lockstep on/off (see [`MotorBackend::set_lockstep`]).
    pub fn set_lockstep(&mut self, on: bool) {
        self.backend.set_lockstep(on);
    }

    /// Leaves the drive safe (see [`MotorBackend::shutdown`]).
    pub fn shutdown_backend(&mut self) {
        self.backend.shutdown();
    }

    /// The newest plant state, for a model-level drive (see [`MotorBackend::sense_plant`]).
    pub fn sense_plant(&mut self, plant: &polyknee_common::msg::PlantState) {
        self.backend.sense_plant(plant);
    }

    /// Keeps the drive alive between runs (see [`MotorBackend::idle`]).
    pub fn idle(&mut self, now_ns: u64) {
        self.backend.idle(now_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::merged_state;
    use polyknee_common::msg::drive_state::{DISABLED, FAULT, HOLDING, RUNNING};

    #[test]
    fn the_drive_own_state_wins_over_the_guard_intent() {
        assert_eq!(merged_state(RUNNING, None, 0), RUNNING); // model motor: the guard's
        assert_eq!(merged_state(RUNNING, None, 7), FAULT);
        assert_eq!(merged_state(RUNNING, Some(RUNNING), 0), RUNNING);
        assert_eq!(merged_state(HOLDING, Some(RUNNING), 0), HOLDING);
        assert_eq!(merged_state(DISABLED, Some(RUNNING), 0), HOLDING); // enabled at 0 rpm
        assert_eq!(merged_state(RUNNING, Some(DISABLED), 0), DISABLED); // power stage off
        assert_eq!(merged_state(RUNNING, Some(FAULT), 0x8130), FAULT);
    }
}
