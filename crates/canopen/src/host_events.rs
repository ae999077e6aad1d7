//! The public vocabulary of [`DriveHost`](super::host::DriveHost): phases, events, faults
//! and the status it reports.

use super::cia402::Cia402State;
use super::nmt::NmtState;

/// Where the host is in its life cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostPhase {
    /// Created, `start` not called.
    Idle,
    /// NMT Reset Communication sent, waiting for the boot-up.
    Booting,
    /// Running the SDO start-up script.
    Configuring,
    /// NMT started; stepping the CiA 402 machine to Operation enabled (target 0 rpm).
    Enabling,
    /// Operation enabled; the target velocity is streamed.
    Running,
    /// Fault reset in progress (controlword 0x0000 then 0x0080).
    FaultResetting,
    /// A fault was reported; controlword 0x0000 (power off), target 0. Call `fault_reset`.
    Faulted,
    /// `quick_stop` was called; controlword 0x0002. Call `fault_reset` to re-enable.
    QuickStopping,
    /// `shutdown` in progress.
    ShuttingDown,
    /// Shut down (NMT Stop sent, heartbeat off). `start` may be called again.
    Stopped,
}

/// What caused a [`DriveEvent::Fault`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// An EMCY from the drive (`code` = EPOS4 error code).
    Emcy,
    /// The statusword shows Fault without an EMCY seen (`code` = 0x603F from TPDO2).
    DriveFault,
    /// The drive refused a start-up write or read (`code` = SDO abort code).
    SdoAbort,
    /// No SDO response in time (`code` = index << 8 | sub).
    SdoTimeout,
    /// Identity, mode or capability read-back does not match (`code` = value read).
    Identity,
    /// No boot-up after NMT Reset Communication.
    BootTimeout,
    /// The drive's heartbeat stopped (`code` = silent time, ms).
    HeartbeatLost,
    /// No TPDO1 for `feedback_timeout_cycles` cycles (`code` = cycles).
    FeedbackLost,
    /// Operation enabled not reached in `enable_timeout_ms`.
    EnableTimeout,
    /// The drive left Operation enabled by itself (`code` = statusword).
    UnexpectedState,
    /// The drive sent a boot-up while in use (reset or power cycle).
    DriveRebooted,
    /// The drive stayed in Fault after the fault reset (`code` = 0x603F).
    FaultResetRefused,
}

/// What the host reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DriveEvent {
    /// The start-up script finished; NMT start sent; enabling follows in `cycle`.
    Configured,
    /// Operation enabled reached.
    Enabled,
    /// A fault. `text` names the node, the object or error code, the decoded reason and a fix.
    Fault {
        /// The cause.
        kind: FaultKind,
        /// The number belonging to `kind` (see [`FaultKind`]).
        code: u32,
        /// Readable message.
        text: String,
    },
    /// A warning EMCY (e.g. 0xFF01 system overloaded); the drive keeps running.
    Warning {
        /// EPOS4 error code.
        code: u16,
        /// Decoded text.
        text: String,
    },
    /// The drive's heartbeat stopped (also reported as a `Fault`).
    HeartbeatLost {
        /// Time since the last heartbeat, ms.
        silent_ms: u64,
    },
    /// `shutdown` finished: the drive is disabled and NMT Stopped, the host heartbeat off.
    ShutdownComplete,
    /// The drive was in Fault at start-up; the host sends the fault-reset edge
    /// (`reset_fault_at_start`). The motor stays at 0 rpm.
    FaultResetAtStart {
        /// Error code 0x603F the drive reported, 0 if none seen yet.
        code: u16,
        /// Which attempt this is, 1..=`fault_reset_attempts`.
        attempt: u32,
        /// Readable message naming the node, the code and its meaning.
        text: String,
    },
    /// A link fault during the run, the drive heard again: the host resets it by itself and
    /// enables it at 0 rpm (see [`crate::host_recovery`]).
    LinkRecovering {
        /// Which attempt this is, 1..=`link_recovery_attempts`.
        attempt: u32,
        /// `link_recovery_attempts`.
        of: u32,
    },
    /// Operation enabled again after a link fault (reported beside `Enabled`).
    LinkRecovered {
        /// Resets it took.
        attempts: u32,
    },
    /// `shutdown` ended without the drive confirming the disable: quick stop and NMT Enter
    /// Pre-operational were sent and its heartbeat consumer left armed (phase Stopped).
    ShutdownUnconfirmed {
        /// Readable warning: the state seen and what was done.
        text: String,
    },
}

/// The drive as the host last saw it (TPDO1, TPDO2, heartbeat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStatus {
    /// Host phase.
    pub phase: HostPhase,
    /// CiA 402 state from the last statusword; `None` before the first TPDO1 or for a word
    /// that matches no CiA 402 pattern.
    pub state: Option<Cia402State>,
    /// Last statusword 0x6041.
    pub statusword: u16,
    /// Velocity actual 0x606C, motor rpm.
    pub velocity_rpm: i32,
    /// Position actual 0x6064, increments.
    pub position_inc: i32,
    /// Torque actual 0x6077, per mille of the rated torque.
    pub torque_permille: i16,
    /// Error code 0x603F from TPDO2 (or the last EMCY), 0 = none.
    pub error_code: u16,
    /// The drive's NMT state from its heartbeat.
    pub drive_nmt: Option<NmtState>,
    /// Time of the last TPDO1, ns.
    pub last_feedback_ns: Option<u64>,
    /// Consecutive cycles without a TPDO1.
    pub missed_feedback_cycles: u32,
    /// The target velocity sent in the last RPDO1, motor rpm.
    pub target_rpm: i32,
}

/// Why a call was refused (the call had no effect).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DriveHostError {
    /// The call does not apply in this phase.
    #[error("drive host: `{call}` is not possible while {phase:?}")]
    WrongPhase {
        /// The method.
        call: &'static str,
        /// The phase it was called in.
        phase: HostPhase,
    },
}
