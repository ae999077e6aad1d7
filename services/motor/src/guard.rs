//! The actuator guard: what a command becomes before it reaches the drive. No I/O.

use polyknee_common::msg::{MotorCommand, MotorMode, drive_state};

/// What the guard lets through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guarded {
    /// Speed to apply, rpm (0 when holding or disabled).
    pub speed_rpm: f64,
    /// Drive enabled.
    pub enabled: bool,
    /// One of [`drive_state`].
    pub drive_state: u32,
}

/// Validates commands; counts every intervention.
#[derive(Debug, Clone)]
pub struct MotorGuard {
    max_rpm: f64,
    /// Commands rejected (NaN/inf, beyond the limit, unknown mode).
    pub rejected: u64,
    /// Periods held because no fresh command was there.
    pub stale_holds: u64,
}

impl MotorGuard {
    /// A guard that accepts speeds up to `max_rpm` in magnitude.
    pub fn new(max_rpm: f64) -> Self {
        Self {
            max_rpm,
            rejected: 0,
            stale_holds: 0,
        }
    }

    /// `None` means no fresh command this period (stale): hold.
    pub fn check(&mut self, cmd: Option<&MotorCommand>) -> Guarded {
        let hold = Guarded {
            speed_rpm: 0.0,
            enabled: true,
            drive_state: drive_state::HOLDING,
        };
        let Some(cmd) = cmd else {
            self.stale_holds += 1;
            return hold;
        };
        match MotorMode::from_u32(cmd.mode) {
            Some(MotorMode::Run) => {
                if cmd.speed_rpm.is_finite() && cmd.speed_rpm.abs() <= self.max_rpm {
                    Guarded {
                        speed_rpm: cmd.speed_rpm,
                        enabled: true,
                        drive_state: drive_state::RUNNING,
                    }
                } else {
                    self.rejected += 1;
                    tracing::warn!(
                        "motor: rejected speed command {} rpm (limit ±{} rpm): holding",
                        cmd.speed_rpm,
                        self.max_rpm
                    );
                    hold
                }
            }
            Some(MotorMode::Hold) => hold,
            Some(MotorMode::Disable) => Guarded {
                speed_rpm: 0.0,
                enabled: false,
                drive_state: drive_state::DISABLED,
            },
            None => {
                self.rejected += 1;
                tracing::warn!(
                    "motor: rejected command with unknown mode {}: holding",
                    cmd.mode
                );
                hold
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_commands_become_holds_and_are_counted() {
        let mut g = MotorGuard::new(5000.0);
        assert_eq!(
            g.check(Some(&MotorCommand::run(1, 1200.0))).speed_rpm,
            1200.0
        );
        for bad in [f64::NAN, f64::INFINITY, -5000.1, 1e9] {
            let out = g.check(Some(&MotorCommand::run(1, bad)));
            assert_eq!(out.speed_rpm, 0.0);
            assert_eq!(out.drive_state, drive_state::HOLDING);
        }
        assert_eq!(g.rejected, 4);
        let mut weird = MotorCommand::run(1, 100.0);
        weird.mode = 77;
        assert_eq!(g.check(Some(&weird)).speed_rpm, 0.0);
        assert_eq!(g.rejected, 5);
        assert_eq!(g.check(None).drive_state, drive_state::HOLDING);
        assert_eq!(g.stale_holds, 1);
    }
}
