//! One contract per topic: name, payload, QoS, nominal period and deadline.
//!
//! Every process opens a topic through `polyknee_runtime::ipc::Domain::publisher` /
//! `Domain::subscriber` with the contract below, so the QoS is identical
//! everywhere (iceoryx2 rejects an `open` that asks for more than the creator set).

use std::marker::PhantomData;
use std::time::Duration;

use crate::msg::*;

/// The contract of one topic with payload `T`.
#[derive(Debug)]
pub struct Topic<T> {
    /// iceoryx2 service name (also used for the paired event service).
    pub name: &'static str,
    /// Maximum number of publishers (1 for every data topic: one writer per topic).
    pub max_publishers: usize,
    /// Maximum number of subscribers.
    pub max_subscribers: usize,
    /// Samples kept for late joiners.
    pub history: usize,
    /// Largest subscriber queue allowed (the recorder uses it; control loops use 2).
    pub max_buffer: usize,
    /// Nominal period in control periods (1 = every tick).
    pub period_ticks: u32,
    /// Deadline in control periods: a subscriber that waits longer reacts (docs/PERFORMANCE.md, timing contract).
    pub deadline_ticks: u32,
    _payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    const fn data(name: &'static str, max_publishers: usize, deadline_ticks: u32) -> Self {
        Self {
            name,
            max_publishers,
            max_subscribers: 12,
            history: 1,
            max_buffer: RECORDER_BUFFER,
            period_ticks: 1,
            deadline_ticks,
            _payload: PhantomData,
        }
    }

    /// Nominal period for a control period of `control_period`.
    pub fn period(&self, control_period: Duration) -> Duration {
        control_period * self.period_ticks
    }

    /// Deadline for a control period of `control_period` (at least 2 ms: the WaitSet timer has
    /// 1 ms granularity).
    pub fn deadline(&self, control_period: Duration) -> Duration {
        (control_period * self.deadline_ticks).max(Duration::from_millis(2))
    }
}

/// Subscriber queue of the recorder (the supervisor); control loops use [`CONTROL_BUFFER`].
pub const RECORDER_BUFFER: usize = 2048;
/// Subscriber queue of control loops: latest value wins.
pub const CONTROL_BUFFER: usize = 4;
/// How far the lockstep plant may run ahead of the recorder, ticks (below [`RECORDER_BUFFER`]).
pub const LOCKSTEP_WINDOW_TICKS: u64 = 512;

/// Encoder samples; the encoder is the clock in real time.
pub const ENCODER: Topic<EncoderSample> = Topic::data("polyknee/encoder", 1, 3);
/// Gait reference for each encoder tick.
pub const REFERENCE: Topic<ReferenceSample> = Topic::data("polyknee/reference", 1, 3);
/// Motor speed command: exactly one commander.
pub const MOTOR_COMMAND: Topic<MotorCommand> = Topic::data("polyknee/motor/command", 1, 3);
/// Motor state after each command.
pub const MOTOR_STATE: Topic<MotorState> = Topic::data("polyknee/motor/state", 1, 3);
/// Simulated plant state (simulation profiles only).
pub const PLANT_STATE: Topic<PlantState> = Topic::data("polyknee/plant/state", 1, 3);
/// Controller internals per tick.
pub const CONTROLLER_STATUS: Topic<ControllerStatus> =
    Topic::data("polyknee/controller/status", 1, 3);
/// Heartbeats of every service (one publisher per service).
pub const HEALTH: Topic<Health> = Topic {
    max_publishers: 8,
    history: 0,
    period_ticks: 50,
    deadline_ticks: 500,
    ..Topic::data("polyknee/health", 8, 500)
};
/// Start/stop and lockstep flow control from the supervisor.
pub const RUN_CONTROL: Topic<RunControl> = Topic {
    max_publishers: 1,
    max_buffer: 16,
    period_ticks: 50,
    deadline_ticks: 500,
    ..Topic::data("polyknee/run/control", 1, 500)
};

/// Arm/disarm requests to the supervisor (`polyknee arm`, `polyknee disarm`).
pub const ARM: Topic<ArmRequest> = Topic {
    max_publishers: 4,
    history: 0,
    max_buffer: 16,
    period_ticks: 500,
    deadline_ticks: 5000,
    ..Topic::data("polyknee/arm", 4, 5000)
};

/// The supervisor's event log, for the recorder (one line per event).
pub const EVENTS: Topic<EventLog> = Topic {
    max_publishers: 2,
    history: 0,
    max_buffer: 256,
    period_ticks: 500,
    deadline_ticks: 5000,
    ..Topic::data("polyknee/events", 2, 5000)
};

/// Whether `prefix` can name an iceoryx2 domain: 1–64 characters from `[A-Za-z0-9_-]`.
pub fn is_valid_domain(prefix: &str) -> bool {
    !prefix.is_empty()
        && prefix.len() <= 64
        && prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// The request-response service of the operator's acknowledged commands (`polyknee arm`,
/// `disarm`, `stop`): the supervisor serves it; `OPERATOR_SERVICE/request` and
/// `OPERATOR_SERVICE/reply` are the events that wake the server and the asker.
pub const OPERATOR_SERVICE: &str = "polyknee/operator";
