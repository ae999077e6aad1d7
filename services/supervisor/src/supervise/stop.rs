//! The stop sequence: STOP (disarmed: the controller publishes a hold, the motor service holds
//! and disables the drive), then the services leave on their own within the grace; who is left
//! gets SIGTERM, then SIGKILL; then the summary. And the check that the actuator was left in a
//! hold.

use polyknee_common::msg::{MotorState, drive_state};

/// Where the stop sequence is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopStage {
    /// STOP sent at `since_ns`; waiting for the services to leave.
    Grace {
        /// When STOP was sent, ns.
        since_ns: u64,
    },
    /// SIGTERM sent at `since_ns` to the ones left.
    Terminated {
        /// When SIGTERM was sent, ns.
        since_ns: u64,
    },
}

/// What the stop sequence does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopStep {
    /// Keep waiting.
    Wait,
    /// Everyone left: write the summary.
    Finish,
    /// The grace is over: SIGTERM to the ones left.
    Terminate,
    /// SIGTERM did not end them either: SIGKILL, then the summary.
    Kill,
}

impl StopStage {
    /// The step at `now_ns` with `alive` processes left.
    pub fn step(&self, now_ns: u64, alive: usize, timing: &super::Timing) -> StopStep {
        if alive == 0 {
            return StopStep::Finish;
        }
        match *self {
            StopStage::Grace { since_ns } if now_ns >= since_ns + timing.stop_grace_ns => {
                StopStep::Terminate
            }
            StopStage::Terminated { since_ns } if now_ns >= since_ns + timing.term_grace_ns => {
                StopStep::Kill
            }
            _ => StopStep::Wait,
        }
    }

    /// When the next step is due at the latest, ns.
    pub fn due_ns(&self, timing: &super::Timing) -> u64 {
        match *self {
            StopStage::Grace { since_ns } => since_ns + timing.stop_grace_ns,
            StopStage::Terminated { since_ns } => since_ns + timing.term_grace_ns,
        }
    }
}

/// Whether the motor service's last word (`last`: its newest state) was a commanded hold or a
/// disabled drive, with the event-log line that says so.
pub fn shutdown_hold(last: Option<&MotorState>) -> (bool, String) {
    match last {
        Some(m) if matches!(m.drive_state, drive_state::HOLDING | drive_state::DISABLED) => (
            true,
            format!(
                "actuator commanded to hold: last motor state {} (speed {:.1} rpm, ramping to 0 at the acceleration limit)",
                if m.drive_state == drive_state::HOLDING {
                    "HOLDING"
                } else {
                    "DISABLED"
                },
                m.speed_rpm
            ),
        ),
        Some(m) => (
            false,
            format!(
                "WARNING: the motor's last state was drive state {} at {:.1} rpm, not a hold",
                m.drive_state, m.speed_rpm
            ),
        ),
        None => (
            false,
            "WARNING: no motor state at the end of the run: hold not confirmed".into(),
        ),
    }
}
