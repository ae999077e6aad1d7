//! Guard + drive for one period. No I/O (the backend may do I/O; the simulated one does not).

use polyknee_common::msg::{Header, MotorCommand, MotorState};

use crate::backend::MotorBackend;
use crate::guard::MotorGuard;

/// The motor service's core.
#[derive(Debug, Clone)]
pub struct MotorCore<B> {
    /// The guard (its counters are public).
    pub guard: MotorGuard,
    backend: B,
}

impl<B: MotorBackend> MotorCore<B> {
    /// Core over `backend` with a guard limit of `max_rpm`.
    pub fn new(backend: B, max_rpm: f64) -> Self {
        Self {
            guard: MotorGuard::new(max_rpm),
            backend,
        }
    }

    /// Applies `cmd` (or a hold if `None`: stale) for the `dt_s` starting at `now_ns`; the state
    /// is stamped with `tick`.
    pub fn period(
        &mut self,
        tick: u64,
        now_ns: u64,
        cmd: Option<&MotorCommand>,
        dt_s: f64,
    ) -> MotorState {
        let g = self.guard.check(cmd);
        let r = self.backend.apply(now_ns, g.speed_rpm, g.enabled, dt_s);
        MotorState {
            header: Header {
                tick,
                ..Header::default()
            },
            speed_start_rpm: r.speed_start_rpm,
            speed_rpm: r.speed_rpm,
            applied_rpm: g.speed_rpm,
            drive_state: if r.fault_code != 0 {
                polyknee_common::msg::drive_state::FAULT
            } else {
                g.drive_state
            },
            fault_code: r.fault_code,
            rejected_commands: self.guard.rejected,
            stale_holds: self.guard.stale_holds,
        }
    }

    /// Lockstep on/off (see [`MotorBackend::set_lockstep`]).
    pub fn set_lockstep(&mut self, on: bool) {
        self.backend.set_lockstep(on);
    }

    /// Leaves the drive safe (see [`MotorBackend::shutdown`]).
    pub fn shutdown_backend(&mut self) {
        self.backend.shutdown();
    }

    /// Keeps the drive alive between runs (see [`MotorBackend::idle`]).
    pub fn idle(&mut self, now_ns: u64) {
        self.backend.idle(now_ns);
    }
}
