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

    /// Applies `cmd` (or a hold if `None`: stale) for `dt_s`; the state is stamped with `tick`.
    pub fn period(&mut self, tick: u64, cmd: Option<&MotorCommand>, dt_s: f64) -> MotorState {
        let g = self.guard.check(cmd);
        let r = self.backend.apply(g.speed_rpm, g.enabled, dt_s);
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
}
