//! Fixed-size messages exchanged between the polyknee processes.
//!
//! Every payload is `#[repr(C)]`, `Copy`, has no pointers and starts with a [`Header`]. Each type
//! carries an explicit, versioned iceoryx2 `type_name` (`polyknee::EncoderSample/v1`): change
//! the version whenever the layout changes, so that an old binary fails to connect instead of
//! reading garbage. Units are in the field names.

#[cfg(feature = "zero-copy")]
use iceoryx2::prelude::*;

/// Common header of every sample.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::Header/v1")
)]
pub struct Header {
    /// Per-publisher sequence number, starting at 0 when the publisher starts.
    pub seq: u64,
    /// Control tick this sample belongs to: time = tick × control period.
    pub tick: u64,
    /// CLOCK_MONOTONIC when the sample was published, ns (comparable across processes).
    pub stamp_ns: u64,
}

/// Bit flags of [`EncoderSample::status`].
pub mod encoder_status {
    /// The reading is valid.
    pub const OK: u32 = 0;
    /// The device gave no reading this period (the previous value is repeated).
    pub const NO_READING: u32 = 1;
    /// The reading was rejected as physically implausible.
    pub const IMPLAUSIBLE: u32 = 2;
    /// The angle could not be converted through the linkage (outside its range).
    pub const OUT_OF_RANGE: u32 = 4;
}

/// `polyknee/encoder`: one AMT203-V reading converted through the linkage and eq. 10.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::EncoderSample/v1")
)]
pub struct EncoderSample {
    /// Header; `tick` is the control tick this reading was taken at.
    pub header: Header,
    /// Raw absolute position, counts (0..counts_per_turn).
    pub counts: u32,
    /// Bit set of [`encoder_status`] flags (0 = ok).
    pub status: u32,
    /// Encoder (linkage) angle θ4, degrees.
    pub encoder_deg: f64,
    /// Knee angle θp (eq. 1–7), degrees.
    pub knee_deg: f64,
    /// Rod length x from eq. 10, mm.
    pub rod_mm: f64,
}

/// `polyknee/reference`: the planner's reference for one tick.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::ReferenceSample/v1")
)]
pub struct ReferenceSample {
    /// Header; `tick` matches the encoder sample this reference was made for.
    pub header: Header,
    /// Trajectory time, s.
    pub t_s: f64,
    /// Knee angle, degrees.
    pub knee_deg: f64,
    /// Knee angular velocity, deg/s.
    pub knee_deg_s: f64,
    /// Knee angular acceleration, deg/s².
    pub knee_deg_s2: f64,
    /// Knee angular jerk, deg/s³.
    pub knee_deg_s3: f64,
    /// Rod length reference, mm.
    pub rod_mm: f64,
    /// Rod velocity reference, mm/s.
    pub rod_mm_s: f64,
    /// Rod acceleration reference, mm/s².
    pub rod_mm_s2: f64,
    /// Rod jerk reference, mm/s³.
    pub rod_mm_s3: f64,
}

impl ReferenceSample {
    /// The payload of `reference` for the instant `t_s`, s (the one conversion between the
    /// model's [`Reference`](polyknee_models::reference::Reference) and the topic's payload).
    pub fn new(header: Header, t_s: f64, r: &polyknee_models::reference::Reference) -> Self {
        Self {
            header,
            t_s,
            knee_deg: r.knee_deg,
            knee_deg_s: r.knee_deg_s,
            knee_deg_s2: r.knee_deg_s2,
            knee_deg_s3: r.knee_deg_s3,
            rod_mm: r.rod_mm,
            rod_mm_s: r.rod_mm_s,
            rod_mm_s2: r.rod_mm_s2,
            rod_mm_s3: r.rod_mm_s3,
        }
    }

    /// The model's reference value this payload carries.
    pub fn reference(&self) -> polyknee_models::reference::Reference {
        polyknee_models::reference::Reference {
            knee_deg: self.knee_deg,
            knee_deg_s: self.knee_deg_s,
            knee_deg_s2: self.knee_deg_s2,
            knee_deg_s3: self.knee_deg_s3,
            rod_mm: self.rod_mm,
            rod_mm_s: self.rod_mm_s,
            rod_mm_s2: self.rod_mm_s2,
            rod_mm_s3: self.rod_mm_s3,
        }
    }
}

/// Modes of a [`MotorCommand`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotorMode {
    /// Zero speed with the drive enabled: the EHA holds by hydraulic lock.
    Hold = 0,
    /// Follow `speed_rpm`.
    Run = 1,
    /// Disable the drive (power stage off).
    Disable = 2,
}

impl MotorMode {
    /// Decodes a wire value; anything unknown is `None` (the motor then holds).
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Hold),
            1 => Some(Self::Run),
            2 => Some(Self::Disable),
            _ => None,
        }
    }
}

/// `polyknee/motor/command`: the controller's speed command (one publisher only).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::MotorCommand/v1")
)]
pub struct MotorCommand {
    /// Header; `tick` is the encoder tick the command was computed from.
    pub header: Header,
    /// Motor shaft speed command, rpm (positive extends the rod).
    pub speed_rpm: f64,
    /// A [`MotorMode`] as `u32`.
    pub mode: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl MotorCommand {
    /// A hold command (zero speed, drive enabled) for `tick`.
    pub fn hold(tick: u64) -> Self {
        Self {
            header: Header {
                tick,
                ..Header::default()
            },
            speed_rpm: 0.0,
            mode: MotorMode::Hold as u32,
            reserved: 0,
        }
    }
    /// A run command at `speed_rpm` for `tick`.
    pub fn run(tick: u64, speed_rpm: f64) -> Self {
        Self {
            speed_rpm,
            mode: MotorMode::Run as u32,
            ..Self::hold(tick)
        }
    }
}

/// Drive states reported in [`MotorState::drive_state`].
pub mod drive_state {
    /// Power stage off.
    pub const DISABLED: u32 = 0;
    /// Enabled, following the speed command.
    pub const RUNNING: u32 = 1;
    /// Enabled, holding zero speed (stale, invalid or hold command).
    pub const HOLDING: u32 = 2;
    /// Fault; see `fault_code`.
    pub const FAULT: u32 = 3;
}

/// Bits of [`MotorState::sensing`]: which of the drive's measurements the state carries.
pub mod motor_sensing {
    /// [`MotorState::position_inc`] holds the drive's position actual (0x6064).
    pub const POSITION: u32 = 1;
    /// [`MotorState::torque_mnm`] holds the drive's torque actual (0x6077).
    pub const TORQUE: u32 = 2;
}

/// `polyknee/motor/state`: what the drive reports after applying a command for one period.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::MotorState/v2")
)]
pub struct MotorState {
    /// Header; `tick` is the tick of the command that was applied.
    pub header: Header,
    /// Actual motor speed at the start of the period, rpm.
    pub speed_start_rpm: f64,
    /// Actual motor speed at the end of the period, rpm.
    pub speed_rpm: f64,
    /// Speed being applied after the guards, rpm.
    pub applied_rpm: f64,
    /// One of [`drive_state`].
    pub drive_state: u32,
    /// Drive fault code (0 = none).
    pub fault_code: u32,
    /// Motor position actual (0x6064), increments of the motor encoder
    /// (`sensing.motor_counts_per_turn` per motor turn, positive extending the rod), sampled at
    /// the SYNC of the period the command applies to (its start); wraps as the drive's INT32
    /// does (compare with `wrapping_sub`). Valid when `sensing` has
    /// [`motor_sensing::POSITION`].
    pub position_inc: i32,
    /// Bit set of [`motor_sensing`]: which of `position_inc` and `torque_mnm` this state
    /// carries (0 before the drive's first TPDO2, or from a backend without them).
    pub sensing: u32,
    /// Motor torque actual, mN·m (0x6077 ‰ × `sensing.rated_torque_mnm` / 1000), sampled with
    /// `position_inc`. Valid when `sensing` has [`motor_sensing::TORQUE`].
    pub torque_mnm: f64,
    /// Commands rejected by the guard so far (NaN, out of range, unknown mode).
    pub rejected_commands: u64,
    /// Periods spent holding because the command was stale.
    pub stale_holds: u64,
}

/// `polyknee/plant/state`: the simulated EHA and leg (ground truth, simulation only).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::PlantState/v3")
)]
pub struct PlantState {
    /// Header; `tick` is the tick at which this state holds.
    pub header: Header,
    /// True rod length, mm.
    pub rod_mm: f64,
    /// True rod velocity, mm/s.
    pub rod_mm_s: f64,
    /// True knee angle (exact inverse of eq. 10), degrees.
    pub knee_deg: f64,
    /// True encoder (linkage) angle θ4, degrees.
    pub encoder_deg: f64,
    /// Cap-side chamber pressure, bar.
    pub p1_bar: f64,
    /// Rod-side chamber pressure, bar.
    pub p2_bar: f64,
    /// Ideal pump flow, mm³/s.
    pub pump_flow_mm3_s: f64,
    /// Total leakage flow, mm³/s.
    pub leakage_mm3_s: f64,
    /// Make-up flow from the reservoir, mm³/s.
    pub makeup_mm3_s: f64,
    /// Relief (and shuttle vent) flow to the reservoir, mm³/s.
    pub relief_mm3_s: f64,
    /// End-stop contact: −1 at 0 mm, +1 at full stroke, 0 free.
    pub end_stop: i32,
    /// CiA 402 state of the simulated EPOS4 (a [`sim_drive`] code; 0 = no simulated drive).
    pub drive_state: u32,
    /// Motor speed driving the pump, rpm (the simulated drive's, when there is one).
    pub motor_rpm: f64,
    /// Motor-side turns of the pump's shaft since the plant started (the integral of the speed
    /// the pump saw, after the drive line), turns; positive extends the rod.
    pub motor_turns: f64,
    /// True motor torque, mN·m (`SensingConfig::sim_torque_mnm` of p1 − p2 at `motor_rpm`).
    pub motor_torque_mnm: f64,
}

/// Codes of [`PlantState::drive_state`] for the simulated EPOS4 (CiA 402 states).
pub mod sim_drive {
    /// No simulated drive in this graph (model-level motor).
    pub const NONE: u32 = 0;
    /// Switch on disabled / not ready (power stage off).
    pub const DISABLED: u32 = 1;
    /// Ready to switch on / switched on.
    pub const READY: u32 = 2;
    /// Operation enabled: following the velocity command.
    pub const OPERATION_ENABLED: u32 = 3;
    /// Quick stop active (e.g. host heartbeat lost).
    pub const QUICK_STOP: u32 = 4;
    /// Fault reaction or fault.
    pub const FAULT: u32 = 5;
}

/// Controller states reported in [`ControllerStatus::state`].
pub mod controller_state {
    /// Tracking.
    pub const RUNNING: u32 = 0;
    /// Holding: input stale or missing.
    pub const HOLD_STALE: u32 = 1;
    /// Holding: input invalid (NaN, implausible).
    pub const HOLD_INVALID: u32 = 2;
    /// Waiting for the first samples.
    pub const WAITING: u32 = 3;
}

/// Bits of [`ControllerStatus::flags`].
pub mod controller_flags {
    /// The reference was beyond the soft limits of the range of motion and was clamped.
    pub const REFERENCE_CLAMPED: u32 = 1;
    /// The encoder did not change while the motor moved the rod: taken as frozen, holding.
    pub const ENCODER_FROZEN: u32 = 2;
    /// Fused feedback: the AMT203-V and the motor's encoder disagreed beyond the estimator's
    /// gate for `controller.fusion.lose_lock_after` readings: holding, the estimator restarts.
    pub const FUSION_LOST: u32 = 4;
}

/// `polyknee/controller/status`: internals of the control law for one tick.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::ControllerStatus/v3")
)]
pub struct ControllerStatus {
    /// Header.
    pub header: Header,
    /// 0 = smc, 1 = pid, 2 = open-loop, 3 = eso-smc.
    pub kind: u32,
    /// One of [`controller_state`].
    pub state: u32,
    /// Sliding variable s, mm/s² (SMC).
    pub s: f64,
    /// Tracking error x − x_d, mm.
    pub error_mm: f64,
    /// Equivalent control û, mm/s³ (SMC).
    pub u_hat: f64,
    /// Switching gain k, mm/s³ (SMC).
    pub k: f64,
    /// Speed command, rpm.
    pub speed_cmd_rpm: f64,
    /// Estimated rod length, mm.
    pub rod_est_mm: f64,
    /// Estimated rod velocity, mm/s.
    pub rod_est_mm_s: f64,
    /// Estimated rod acceleration, mm/s².
    pub rod_est_mm_s2: f64,
    /// 1 if the command was saturated at the speed limit.
    pub saturated: u32,
    /// Bit set of [`controller_flags`].
    pub flags: u32,
    /// Deadline misses of the encoder input so far.
    pub deadline_misses: u64,
    /// Fused feedback (`controller.feedback = "fused"`): the estimator's rod length at the
    /// encoder's instant, mm (NaN on the encoder alone, or before its first estimate).
    pub fused_rod_mm: f64,
    /// Its standard deviation, mm (NaN as `fused_rod_mm`).
    pub fused_sigma_mm: f64,
}

/// Service identities used in [`Health::service`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceId {
    /// polyknee-encoder
    Encoder = 1,
    /// polyknee-motor
    Motor = 2,
    /// polyknee-controller
    Controller = 3,
    /// polyknee-planner
    Planner = 4,
    /// polyknee-plant-sim
    PlantSim = 5,
    /// polyknee-recorder
    Recorder = 6,
    /// polyknee-bridge (Foxglove and Zenoh; outside the armed graph, see [`ServiceId::arms`])
    Bridge = 7,
}

impl ServiceId {
    /// All services, in start order.
    pub const ALL: [ServiceId; 6] = [
        ServiceId::Recorder,
        ServiceId::PlantSim,
        ServiceId::Motor,
        ServiceId::Encoder,
        ServiceId::Planner,
        ServiceId::Controller,
    ];
    /// Services a profile may add to the graph besides [`ServiceId::ALL`], in start order
    /// (after them).
    pub const OPTIONAL: [ServiceId; 1] = [ServiceId::Bridge];
    /// The service's short name (`encoder`, `plant-sim`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ServiceId::Encoder => "encoder",
            ServiceId::Motor => "motor",
            ServiceId::Controller => "controller",
            ServiceId::Planner => "planner",
            ServiceId::PlantSim => "plant-sim",
            ServiceId::Recorder => "recorder",
            ServiceId::Bridge => "bridge",
        }
    }
    /// Decodes a wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL
            .into_iter()
            .chain(Self::OPTIONAL)
            .find(|s| *s as u32 == v)
    }
    /// The graph is armed only while this service is up: false for the bridge, whose death or
    /// restart never disarms the graph (a viewer's link is not part of the control chain).
    pub fn arms(self) -> bool {
        self != ServiceId::Bridge
    }
}

/// Service life-cycle states reported in [`Health::state`].
pub mod service_state {
    /// Opening ports.
    pub const STARTING: u32 = 0;
    /// Ports open, waiting for the start command.
    pub const READY: u32 = 1;
    /// Running.
    pub const RUNNING: u32 = 2;
    /// Lockstep run complete (plant-sim only).
    pub const DONE: u32 = 3;
    /// Shutting down.
    pub const STOPPING: u32 = 4;
}

/// `polyknee/health`: heartbeat and counters of one service.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::Health/v2")
)]
pub struct Health {
    /// Header; `tick` is the last tick the service handled.
    pub header: Header,
    /// A [`ServiceId`] as `u32`.
    pub service: u32,
    /// One of [`service_state`].
    pub state: u32,
    /// Process id.
    pub pid: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Input deadline misses so far.
    pub deadline_misses: u64,
    /// Samples published so far.
    pub published: u64,
    /// Faults (rejected inputs, implausible readings) so far.
    pub faults: u64,
    /// Timing of the service's subscribed data topics (sample age, deadline slack, misses);
    /// unused slots have `topic == 0`.
    pub inputs: [crate::timing::InputHealth; 2],
}

/// Commands of [`RunControl::command`].
pub mod run_command {
    /// Nothing yet: services wait.
    pub const WAIT: u32 = 0;
    /// Start the run.
    pub const START: u32 = 1;
    /// Stop: services hold, then exit.
    pub const STOP: u32 = 2;
}

/// `polyknee/run/control`: the supervisor's start/stop and lockstep flow control.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::RunControl/v2")
)]
pub struct RunControl {
    /// Header.
    pub header: Header,
    /// One of [`run_command`].
    pub command: u32,
    /// 1 for lockstep, 0 for real time.
    pub lockstep: u32,
    /// CLOCK_MONOTONIC of tick 0 in real time, ns.
    pub start_ns: u64,
    /// Last tick of the run (the plant stops after it).
    pub end_tick: u64,
    /// Lockstep flow control: the supervisor has recorded every tick up to this one.
    pub ack_tick: u64,
    /// 1 when the graph is armed: every service healthy and (with `run.arming = "manual"`)
    /// `polyknee arm` given. The motor holds while it is 0.
    pub armed: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// `polyknee/arm`: a request to arm (1) or disarm (0) the running graph (`polyknee arm`).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::ArmRequest/v1")
)]
pub struct ArmRequest {
    /// Header.
    pub header: Header,
    /// 1 = arm, 0 = disarm.
    pub arm: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// Access to the [`Header`] every payload starts with.
pub trait HasHeader {
    /// The header, mutable (the publisher fills sequence and stamp).
    fn header_mut(&mut self) -> &mut Header;
    /// The header.
    fn header(&self) -> &Header;
}

macro_rules! impl_has_header {
    ($($t:ty),*) => {$(
        impl HasHeader for $t {
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
            fn header(&self) -> &Header { &self.header }
        }
    )*};
}
impl_has_header!(
    EncoderSample,
    ReferenceSample,
    MotorCommand,
    MotorState,
    PlantState,
    ControllerStatus,
    Health,
    RunControl,
    ArmRequest,
    EventLog
);

/// Severity of an [`EventLog`] entry (Foxglove `Log` levels).
pub mod event_level {
    /// Information.
    pub const INFO: u32 = 2;
    /// Warning.
    pub const WARNING: u32 = 3;
    /// Error.
    pub const ERROR: u32 = 4;
}

/// Longest event text carried by an [`EventLog`], bytes (longer texts are cut at a char
/// boundary).
pub const EVENT_TEXT_BYTES: usize = 240;

/// What an [`OperatorRequest`] asks.
pub mod operator_command {
    /// `polyknee arm`: arm the graph (manual-arming profiles).
    pub const ARM: u32 = 1;
    /// `polyknee disarm`: the motor holds.
    pub const DISARM: u32 = 2;
    /// `polyknee stop`: end the run as SIGTERM to `polyknee run` does.
    pub const STOP: u32 = 3;
}

/// How the supervisor answered an [`OperatorRequest`] ([`OperatorReply::outcome`]).
pub mod operator_outcome {
    /// Done: armed, disarmed, or (the final answer to a stop) stopped.
    pub const DONE: u32 = 0;
    /// Accepted and under way (a stop): the final answer follows.
    pub const ACCEPTED: u32 = 1;
    /// Refused: the text says why and what to do.
    pub const REFUSED: u32 = 2;
}

/// Bytes of [`OperatorReply::text`].
pub const OPERATOR_TEXT_BYTES: usize = 200;

/// `polyknee/operator` request: one operator command to the supervisor of a domain.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::OperatorRequest/v1")
)]
pub struct OperatorRequest {
    /// One of [`operator_command`].
    pub command: u32,
    /// Process id of the asker (shown in the event log).
    pub pid: u32,
}

/// `polyknee/operator` response: the supervisor's answer, UTF-8 text included.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::OperatorReply/v1")
)]
pub struct OperatorReply {
    /// One of [`operator_outcome`].
    pub outcome: u32,
    /// Bytes of `text` in use.
    pub len: u32,
    /// The answer (`armed`, `refused: motor is down …`), UTF-8, `len` bytes.
    pub text: [u8; OPERATOR_TEXT_BYTES],
}

impl OperatorReply {
    /// A reply with `outcome` and `text` (cut at a character boundary to fit).
    pub fn new(outcome: u32, text: &str) -> Self {
        let mut end = text.len().min(OPERATOR_TEXT_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut buf = [0u8; OPERATOR_TEXT_BYTES];
        buf[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self {
            outcome,
            len: end as u32,
            text: buf,
        }
    }

    /// The text; a damaged reply gives the longest valid UTF-8 prefix.
    pub fn text(&self) -> &str {
        let n = (self.len as usize).min(OPERATOR_TEXT_BYTES);
        match std::str::from_utf8(&self.text[..n]) {
            Ok(t) => t,
            Err(e) => std::str::from_utf8(&self.text[..e.valid_up_to()]).unwrap_or_default(),
        }
    }
}

/// `polyknee/events`: one line of the supervisor's event log (start, ready, restart, stop ...).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("polyknee::EventLog/v1")
)]
pub struct EventLog {
    /// Header.
    pub header: Header,
    /// One of [`event_level`].
    pub level: u32,
    /// Bytes of `text` in use.
    pub len: u32,
    /// UTF-8 text, `len` bytes.
    pub text: [u8; EVENT_TEXT_BYTES],
}

impl Default for EventLog {
    fn default() -> Self {
        Self {
            header: Header::default(),
            level: event_level::INFO,
            len: 0,
            text: [0; EVENT_TEXT_BYTES],
        }
    }
}

impl EventLog {
    /// An entry of `level` with `text` (cut to [`EVENT_TEXT_BYTES`] at a char boundary).
    pub fn new(level: u32, text: &str) -> Self {
        let mut end = text.len().min(EVENT_TEXT_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut e = Self {
            level,
            len: end as u32,
            ..Self::default()
        };
        e.text[..end].copy_from_slice(&text.as_bytes()[..end]);
        e
    }

    /// The text (invalid UTF-8 is replaced).
    pub fn text(&self) -> String {
        let n = (self.len as usize).min(EVENT_TEXT_BYTES);
        String::from_utf8_lossy(&self.text[..n]).into_owned()
    }
}

/// The versioned type name of a message (`polyknee::EncoderSample/v1`), without iceoryx2: the
/// same string as its `ZeroCopySend::type_name()` with the feature `zero-copy` (a test of
/// polyknee-runtime checks that they agree). Recordings name their types with it.
pub trait TypeName {
    /// The versioned type name.
    const TYPE_NAME: &'static str;
}

macro_rules! type_names {
    ($($t:ty => $name:literal;)*) => {$(
        impl TypeName for $t {
            const TYPE_NAME: &'static str = $name;
        }
    )*};
}

type_names! {
    Header => "polyknee::Header/v1";
    EncoderSample => "polyknee::EncoderSample/v1";
    ReferenceSample => "polyknee::ReferenceSample/v1";
    MotorCommand => "polyknee::MotorCommand/v1";
    MotorState => "polyknee::MotorState/v2";
    PlantState => "polyknee::PlantState/v3";
    ControllerStatus => "polyknee::ControllerStatus/v3";
    Health => "polyknee::Health/v2";
    RunControl => "polyknee::RunControl/v2";
    ArmRequest => "polyknee::ArmRequest/v1";
    EventLog => "polyknee::EventLog/v1";
    OperatorRequest => "polyknee::OperatorRequest/v1";
    OperatorReply => "polyknee::OperatorReply/v1";
    crate::timing::InputHealth => "polyknee::InputHealth/v1";
}

#[cfg(test)]
mod operator_tests {
    use super::*;

    #[test]
    fn a_reply_keeps_its_text_and_cuts_long_text_at_a_character_boundary() {
        let r = OperatorReply::new(operator_outcome::DONE, "armed");
        assert_eq!((r.outcome, r.text()), (operator_outcome::DONE, "armed"));
        let long = "é".repeat(150); // 300 bytes, 2 per character
        let r = OperatorReply::new(operator_outcome::REFUSED, &long);
        assert_eq!(r.len as usize, OPERATOR_TEXT_BYTES);
        assert_eq!(r.text(), "é".repeat(OPERATOR_TEXT_BYTES / 2));
        let r = OperatorReply::new(operator_outcome::REFUSED, &format!("x{long}"));
        assert_eq!(r.len as usize, OPERATOR_TEXT_BYTES - 1, "no half character");
    }

    #[test]
    fn a_damaged_reply_gives_its_valid_prefix_not_a_panic() {
        let mut r = OperatorReply::new(operator_outcome::DONE, "armed");
        r.len = u32::MAX;
        // the bytes past the text are zeros: valid UTF-8, read as NUL characters
        assert_eq!(
            r.text(),
            format!("armed{}", "\0".repeat(OPERATOR_TEXT_BYTES - 5))
        );
        r.text[1] = 0xFF;
        assert_eq!(r.text(), "a");
    }
}
