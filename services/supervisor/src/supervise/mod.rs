//! The supervisor's decisions, I/O-free: ordered start, arming, restart by policy with back-off,
//! lockstep flow control and the stop sequence, as one state machine ([`SupervisorCore`]) with
//! time passed in.
//!
//! The shell (`run.rs`) spawns processes, reads the clock, moves iceoryx2 samples and does what
//! the core says: it feeds [`Event`]s with [`SupervisorCore::handle_event`], calls
//! [`SupervisorCore::handle_timeout`] once per pass, then drains [`SupervisorCore::poll_action`].
//! Nothing here sleeps: a restart waiting for its back-off is a timer, and every other service is
//! supervised while it waits.
//!
//! - [`policy`]: restart policy, the restart window and the doubling back-off.
//! - [`arming`]: armed = arm requested (auto at START, manual on `polyknee arm`) and every
//!   service up.
//! - [`flow`]: when to (re)send START and the lockstep `ack_tick`.
//! - [`stop`]: STOP, grace, SIGTERM, SIGKILL, and the shutdown-hold check.
//! - [`counters`]: the services' last heartbeats, the counters of dead instances, the summary
//!   figures.
//! - [`health`]: whether the graph is healthy (what the systemd watchdog is fed on).
//! - [`inject_guard`]: no fault injection on hardware unless asked for.

pub mod arming;
mod core;
pub mod counters;
pub mod flow;
pub mod health;
pub mod inject_guard;
pub mod policy;
pub mod stop;
#[cfg(test)]
mod tests;

use polyknee_common::msg::{Health, RunControl, ServiceId};
use polyknee_common::profile::{Arming, Profile, RestartPolicy, SupervisorConfig};

pub use self::core::{Finished, Phase, SupervisorCore};
pub use self::health::Unhealthy;

/// What the shell tells the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A heartbeat arrived on `polyknee/health`.
    Health(Health),
    /// `polyknee arm` (true) or `polyknee disarm` (false) arrived on `polyknee/arm`.
    ArmRequest(bool),
    /// The supervisor's recorder has joined every tick before `next_tick` into rows; `t_s` is
    /// the time of the last row, s (0 before the first).
    Progress {
        /// First tick not yet joined.
        next_tick: u64,
        /// Time of the last row, s.
        t_s: f64,
    },
    /// The shell started the process that [`Action::Spawn`] asked for.
    Spawned {
        /// Which service.
        id: ServiceId,
        /// Its process id (heartbeats of another pid are an earlier instance's).
        pid: u32,
    },
    /// A service's process ended.
    Exited {
        /// Which service.
        id: ServiceId,
        /// How it ended (`exit status: 1`, `signal: 9 (SIGKILL)`).
        status: String,
        /// It exited with status 0.
        success: bool,
    },
    /// Ctrl-C or SIGTERM to the supervisor.
    StopRequested,
    /// `polyknee stop` asked on `polyknee/operator` (`pid`: the requester's, 0 when unknown):
    /// the same stop as [`Event::StopRequested`].
    StopCommand {
        /// Process id of `polyknee stop`.
        pid: u32,
    },
}

/// An acknowledged operator command ([`SupervisorCore::handle_operator`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorCommand {
    /// `polyknee arm`.
    Arm,
    /// `polyknee disarm`.
    Disarm,
    /// `polyknee stop` by process `pid`.
    Stop {
        /// Process id of the asker.
        pid: u32,
    },
}

/// The core's answer to an [`OperatorCommand`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OperatorAnswer {
    /// Done (`armed`, `disarmed: the motor holds`).
    Done(String),
    /// A stop under way; the final answer comes when the run has ended.
    Stopping(String),
    /// Refused: why, and what to do.
    Refused(String),
}

/// What the core asks the shell to do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start a process of `id`; `instance` 0 is the first, n the n-th restart (a restarted
    /// plant-sim resumes the leg, a restarted recorder writes a file of its own).
    Spawn {
        /// Which service.
        id: ServiceId,
        /// 0 for the first start, n for the n-th restart.
        instance: u64,
    },
    /// Publish on `polyknee/run/control`.
    Send(RunControl),
    /// Remove the resources of dead nodes (after `after` died).
    CleanDeadNodes {
        /// The service that died.
        after: ServiceId,
    },
    /// A line of the event log (also published on `polyknee/events`).
    Log(String),
    /// A warning for the operator's terminal (not in the event log).
    Warn(String),
    /// SIGTERM to the process of `id` (it did not leave on STOP within the grace).
    Terminate(ServiceId),
    /// SIGKILL to the process of `id` and reap it.
    Kill(ServiceId),
    /// The stop sequence is over: drain the last samples and write the summary
    /// ([`SupervisorCore::summary_facts`]).
    Finish,
    /// The run cannot go on; stop everything and report this.
    Fail(Failure),
}

/// Why a run ended in an error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Failure {
    /// A service ended before it became READY.
    #[error("{} exited during start-up ({status})", id.name())]
    StartupExit {
        /// Which service.
        id: ServiceId,
        /// How it ended.
        status: String,
    },
    /// A service did not become READY in time.
    #[error("{} did not become ready within {limit_s} s", id.name())]
    StartupTimeout {
        /// Which service.
        id: ServiceId,
        /// The limit, s.
        limit_s: u64,
    },
    /// Ctrl-C before the graph was started.
    #[error("interrupted during start-up")]
    Interrupted,
    /// A service died during the run and its policy does not restart it (again).
    #[error("{} died during the run ({status}){reason}", id.name())]
    GaveUp {
        /// Which service.
        id: ServiceId,
        /// How it ended.
        status: String,
        /// Why it is not restarted.
        reason: policy::GiveUp,
    },
}

impl Failure {
    /// The service the failure is about (its log tells more), if any.
    pub fn service(&self) -> Option<ServiceId> {
        match self {
            Failure::StartupExit { id, .. }
            | Failure::StartupTimeout { id, .. }
            | Failure::GaveUp { id, .. } => Some(*id),
            Failure::Interrupted => None,
        }
    }
}

/// Fixed delays and steps of the supervision (defaults: what `polyknee run` uses).
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// A starting service must be READY within this, ns.
    pub start_timeout_ns: u64,
    /// Tick 0 of a real-time run is this long after START is sent, ns.
    pub start_delay_ns: u64,
    /// START is repeated at least this often (a restarted service needs to see it), ns.
    pub repeat_ns: u64,
    /// In lockstep, START with a new `ack_tick` goes out once the ack advanced this many ticks.
    pub ack_step_ticks: u64,
    /// After STOP, the services have this long to leave on their own, ns.
    pub stop_grace_ns: u64,
    /// After SIGTERM, this long before SIGKILL, ns.
    pub term_grace_ns: u64,
    /// Pass period of the shell while starting, ns.
    pub start_poll_ns: u64,
    /// Pass period while running in lockstep, ns.
    pub lockstep_poll_ns: u64,
    /// Pass period while running in real time, ns.
    pub real_time_poll_ns: u64,
    /// Pass period while stopping, ns.
    pub stop_poll_ns: u64,
    /// A service not heard from for longer than this is not healthy (heartbeats come every
    /// 100 ms), ns.
    pub heartbeat_timeout_ns: u64,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            start_timeout_ns: 20_000_000_000,
            start_delay_ns: 20_000_000,
            repeat_ns: 50_000_000,
            ack_step_ticks: 32,
            stop_grace_ns: 3_000_000_000,
            term_grace_ns: 2_000_000_000,
            start_poll_ns: 2_000_000,
            lockstep_poll_ns: 200_000,
            real_time_poll_ns: 2_000_000,
            stop_poll_ns: 5_000_000,
            heartbeat_timeout_ns: 1_000_000_000,
        }
    }
}

/// Everything the core decides from: the graph and the profile's `[run]` and `[supervisor]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The services, in start order.
    pub graph: Vec<ServiceId>,
    /// Deterministic lockstep instead of real time.
    pub lockstep: bool,
    /// How the graph is armed.
    pub arming: Arming,
    /// Restart policy per service, limits and back-off.
    pub supervisor: SupervisorConfig,
    /// Last tick of the run.
    pub end_tick: u64,
    /// Real-time run length, ns.
    pub duration_ns: u64,
    /// For the event log: profile name, rate (Hz), duration (s) and domain.
    pub label: RunLabel,
    /// Delays and steps.
    pub timing: Timing,
}

/// The names the event log and warnings use.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunLabel {
    /// Profile name.
    pub profile: String,
    /// Control rate, Hz.
    pub rate_hz: u64,
    /// Run length, s.
    pub duration_s: f64,
    /// iceoryx2 domain (prefix).
    pub domain: String,
}

impl Config {
    /// The configuration of a run of `profile` with `graph` (start order) in `domain`.
    pub fn new(profile: &Profile, graph: Vec<ServiceId>, domain: &str) -> Self {
        Self {
            graph,
            lockstep: profile.run.lockstep,
            arming: profile.run.arming,
            supervisor: profile.supervisor.clone(),
            end_tick: profile.run.end_tick(),
            duration_ns: (profile.run.duration_s * 1e9) as u64,
            label: RunLabel {
                profile: profile.name.clone(),
                rate_hz: profile.run.rate_hz,
                duration_s: profile.run.duration_s,
                domain: domain.to_string(),
            },
            timing: Timing::default(),
        }
    }

    /// The restart policy of `id`.
    pub fn policy(&self, id: ServiceId) -> RestartPolicy {
        self.supervisor.policy(id)
    }
}
