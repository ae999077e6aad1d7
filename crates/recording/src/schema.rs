//! What goes into the MCAP file: one channel per topic, its name, its schema, its encoding.
//!
//! # Encoding: CDR with `ros2msg` schemas
//!
//! Every channel but `/events` uses message encoding `cdr` (OMG CDR, little endian, with the
//! 4-byte encapsulation header, as ROS 2 writes it) and schema encoding `ros2msg`: Foxglove
//! decodes these without ROS, and the schema text is generated from the type's serde
//! description ([`crate::ros2msg`]), so it cannot drift from the bytes. CDR was chosen over
//! protobuf because it writes the `#[repr(C)]` payloads field by field at their natural
//! alignment, bit for bit (every `f64` exactly, NaN payloads included), through the serde
//! derives the messages already have (the `cdr` crate), with no second description of each
//! message to keep in step (a `.proto` file or a hand-built descriptor) and no per-field
//! tags; protobuf's only size advantage, leaving out zero fields, is worth nothing after
//! zstd, which compresses runs of zero bytes to almost nothing (see docs/TELEMETRY.md for the
//! measured figures).
//!
//! - data topics: the iceoryx2 topic name (`polyknee/encoder` …), schema
//!   `polyknee/msg/<Type>` ([`Recorded::ROS2_NAME`]); the channel's metadata `type_name` is the
//!   message's versioned iceoryx2 type name (`polyknee::EncoderSample/v1`), so a reader can tell
//!   an older version;
//! - `/timing/<service>/<topic>`: the timing a service reports for one of its inputs in its
//!   heartbeat ([`InputTiming`]);
//! - `/timing/recorder/<topic>`: the recorder's receive ages of one interval of log time
//!   ([`ReceiveAges`], one message per [`crate::writer::TIMING_INTERVAL_NS`]);
//! - `/events`: the supervisor's event log as `foxglove.Log` in JSON ([`LogEntry`]), for
//!   Foxglove's Log panel (a few messages per run).
//!
//! Recordings made before CDR (issue 11) carry JSON messages with JSON Schemas named
//! `polyknee.<Type>` ([`Recorded::SCHEMA_NAME`]); [`crate::reader`] reads both.

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, EventLog, HasHeader, Health, MotorCommand, MotorState,
    PlantState, ReferenceSample, RunControl,
};
use polyknee_common::timing::InputHealth;
use polyknee_common::topics;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::ros2msg;

/// Message encoding of the data and timing channels.
pub const CDR: &str = "cdr";
/// Schema encoding of the data and timing channels.
pub const ROS2MSG: &str = "ros2msg";
/// Message encoding of `/events` (and of every channel in recordings made before CDR).
pub const JSON: &str = "json";
/// Schema encoding of `/events` (and of every channel in recordings made before CDR).
pub const JSONSCHEMA: &str = "jsonschema";
/// Topic of the event log channel.
pub const EVENTS_TOPIC: &str = "/events";
/// Schema name of the event log channel.
pub const LOG_SCHEMA_NAME: &str = "foxglove.Log";
/// Schema name of the `/timing/<service>/<topic>` channels.
pub const INPUT_TIMING_SCHEMA_NAME: &str = "polyknee/msg/InputTiming";
/// Schema name of the `/timing/recorder/<topic>` channels.
pub const RECEIVE_AGES_SCHEMA_NAME: &str = "polyknee/msg/ReceiveAges";
/// Name of the MCAP metadata record with the run's profile, mode, rate and clock offset.
pub const METADATA_NAME: &str = "polyknee";
/// Key of a data channel's metadata entry with the message's versioned type name
/// (`polyknee::EncoderSample/v1`; absent in recordings made before it was recorded).
pub const TYPE_NAME_KEY: &str = "type_name";

/// A sample type recorded on the channel named after its iceoryx2 topic.
pub trait Recorded: Serialize + DeserializeOwned + Default + HasHeader {
    /// MCAP topic: the iceoryx2 topic name.
    const TOPIC: &'static str;
    /// Schema name in recordings made before CDR: `polyknee.<Type>` (JSON Schema).
    const SCHEMA_NAME: &'static str;
    /// Schema name of the CDR channel: `polyknee/msg/<Type>` (`ros2msg`).
    const ROS2_NAME: &'static str;
    /// The versioned iceoryx2 type name (`polyknee::EncoderSample/v1`), recorded as the
    /// channel's [`TYPE_NAME_KEY`] metadata.
    fn type_name() -> &'static str;
    /// Whether `schema_name` names this type: its CDR or its older JSON schema name.
    fn names_schema(schema_name: &str) -> bool {
        schema_name == Self::ROS2_NAME || schema_name == Self::SCHEMA_NAME
    }
}

macro_rules! recorded {
    ($($t:ident => $topic:expr;)*) => {$(
        impl Recorded for $t {
            const TOPIC: &'static str = $topic.name;
            const SCHEMA_NAME: &'static str = concat!("polyknee.", stringify!($t));
            const ROS2_NAME: &'static str = concat!("polyknee/msg/", stringify!($t));
            fn type_name() -> &'static str {
                <$t as polyknee_common::msg::TypeName>::TYPE_NAME
            }
        }
    )*};
}

recorded! {
    EncoderSample => topics::ENCODER;
    ReferenceSample => topics::REFERENCE;
    MotorCommand => topics::MOTOR_COMMAND;
    MotorState => topics::MOTOR_STATE;
    PlantState => topics::PLANT_STATE;
    ControllerStatus => topics::CONTROLLER_STATUS;
    Health => topics::HEALTH;
    RunControl => topics::RUN_CONTROL;
}

/// The `ros2msg` schema of `T` (name `polyknee/msg/<Type>` and definition text).
pub fn ros2_schema<T: Serialize + Default>() -> ros2msg::Schema {
    // every recorded type is a fixed-size struct of numbers: the walk cannot fail (a test
    // checks each one)
    ros2msg::definition(&T::default()).unwrap_or_else(|e| ros2msg::Schema {
        name: String::new(),
        text: format!("# {e}\n"),
    })
}

/// `value` as CDR (little endian, with the encapsulation header), appended to `out`.
pub fn encode_cdr<T: Serialize>(value: &T, out: &mut Vec<u8>) -> Result<(), cdr::Error> {
    cdr::serialize_into::<_, _, _, cdr::CdrLe>(out, value, cdr::Infinite)
}

/// A CDR message (either byte order, with the encapsulation header) back into `T`.
pub fn decode_cdr<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, cdr::Error> {
    cdr::deserialize_from::<_, T, _>(bytes, cdr::Infinite)
}

/// Topic of the timing channel of `service`'s input `topic`: `/timing/<service>/<topic>`.
pub fn timing_topic(service: &str, topic: &str) -> String {
    format!("/timing/{service}/{topic}")
}

/// One heartbeat's timing of one subscribed topic of one service (from [`InputHealth`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct InputTiming {
    /// Samples taken so far.
    pub samples: u64,
    /// Deadlines that passed without a sample, so far.
    pub misses: u32,
    /// Deadline of the topic, µs.
    pub deadline_us: u32,
    /// Age of the newest sample when it was taken (publish stamp → receive), µs.
    pub age_last_us: u32,
    /// Largest such age so far, µs.
    pub age_max_us: u32,
    /// Smallest deadline slack so far (deadline − gap between two samples), µs;
    /// `i32::MAX` until two samples arrived (as in the heartbeat).
    pub slack_min_us: i32,
}

impl From<&InputHealth> for InputTiming {
    fn from(h: &InputHealth) -> Self {
        Self {
            samples: h.samples,
            misses: h.misses,
            deadline_us: h.deadline_us,
            age_last_us: h.age_last_us,
            age_max_us: h.age_max_us,
            slack_min_us: h.slack_min_us,
        }
    }
}

/// The recorder's receive ages of one topic over one interval of log time: receive time −
/// `header.stamp_ns` of each sample (in real time it includes the recorder's up to 5 ms
/// between drains). Written once per interval instead of once per sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReceiveAges {
    /// `header.tick` of the interval's first sample.
    pub first_tick: u64,
    /// `header.tick` of its last sample.
    pub last_tick: u64,
    /// Samples in the interval.
    pub samples: u32,
    /// Ticks skipped between two consecutive samples of the interval (and since the
    /// previous interval's last): samples the recorder never received.
    pub missing_ticks: u32,
    /// Smallest receive age, µs.
    pub age_min_us: f64,
    /// Mean receive age, µs.
    pub age_mean_us: f64,
    /// Largest receive age, µs.
    pub age_max_us: f64,
}

/// A time as `foxglove.Log` carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LogTime {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds, 0..1e9.
    pub nsec: u32,
}

/// One entry of `/events`, serialized as Foxglove's `foxglove.Log`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct LogEntry {
    /// The event's `header.stamp_ns` (CLOCK_MONOTONIC).
    pub timestamp: LogTime,
    /// Foxglove level: 2 info, 3 warning, 4 error ([`polyknee_common::msg::event_level`]).
    pub level: u32,
    /// The event text.
    pub message: String,
    /// Who logged it.
    pub name: String,
    /// Source file (empty).
    pub file: String,
    /// Source line (0).
    pub line: u32,
}

impl From<&EventLog> for LogEntry {
    fn from(e: &EventLog) -> Self {
        let ns = e.header.stamp_ns;
        Self {
            timestamp: LogTime {
                sec: ns / 1_000_000_000,
                nsec: (ns % 1_000_000_000) as u32,
            },
            level: e.level,
            message: e.text(),
            name: "supervisor".into(),
            file: String::new(),
            line: 0,
        }
    }
}

/// Foxglove's `foxglove.Log` JSON Schema (as published in foxglove/schemas).
pub fn log_schema() -> Vec<u8> {
    let levels = ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]
        .iter()
        .enumerate()
        .map(|(i, t)| serde_json::json!({ "title": t, "const": i }))
        .collect::<Vec<_>>();
    let schema = serde_json::json!({
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "title": "time",
                "description": "Timestamp of log message",
                "properties": {
                    "sec": { "type": "integer", "minimum": 0 },
                    "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
                }
            },
            "level": { "title": "foxglove.LogLevel", "description": "Log level", "oneOf": levels },
            "message": { "type": "string", "description": "Log message" },
            "name": { "type": "string", "description": "Process or node name" },
            "file": { "type": "string", "description": "Filename" },
            "line": { "type": "integer", "minimum": 0, "description": "Line number in the file" }
        }
    });
    serde_json::to_vec(&schema).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names<T: Recorded>() {
        let s = ros2_schema::<T>();
        assert_eq!(s.name, T::ROS2_NAME, "{}", s.text);
        assert!(T::names_schema(T::SCHEMA_NAME) && T::names_schema(T::ROS2_NAME));
        assert!(
            s.text.starts_with("polyknee/msg/Header header\n"),
            "{}",
            s.text
        );
        let mut bytes = Vec::new();
        assert!(encode_cdr(&T::default(), &mut bytes).is_ok());
        assert_eq!(
            &bytes[..4],
            &[0, 1, 0, 0],
            "CDR little endian encapsulation"
        );
    }

    #[test]
    fn every_recorded_type_has_a_ros2_schema_named_after_it() {
        names::<EncoderSample>();
        names::<ReferenceSample>();
        names::<MotorCommand>();
        names::<MotorState>();
        names::<PlantState>();
        names::<ControllerStatus>();
        names::<Health>();
        names::<RunControl>();
        assert_eq!(ros2_schema::<InputTiming>().name, INPUT_TIMING_SCHEMA_NAME);
        assert_eq!(ros2_schema::<ReceiveAges>().name, RECEIVE_AGES_SCHEMA_NAME);
        assert_eq!(EncoderSample::SCHEMA_NAME, "polyknee.EncoderSample");
        let log: serde_json::Value = serde_json::from_slice(&log_schema()).unwrap_or_default();
        assert_eq!(log["properties"]["level"]["oneOf"][4]["title"], "ERROR");
        assert_eq!(log["properties"]["level"]["oneOf"][4]["const"], 4);
    }

    #[test]
    fn cdr_is_bit_exact_nan_included_and_laid_out_as_foxglove_reads_it() {
        let mut s = MotorState {
            speed_rpm: f64::from_bits(0x7ff8_0000_dead_beef),
            applied_rpm: 0.1 + 0.2,
            rejected_commands: u64::MAX,
            position_inc: i32::MIN + 5,
            sensing: polyknee_common::msg::motor_sensing::POSITION,
            torque_mnm: -12.5,
            ..Default::default()
        };
        s.header.stamp_ns = 12_345_678_901_234;
        let mut bytes = Vec::new();
        assert!(encode_cdr(&s, &mut bytes).is_ok());
        // header (3 × u64) right after the 4-byte encapsulation header, then the fields in
        // order at their natural alignment: 3 × f64, drive_state and fault_code (u32),
        // position_inc (i32) and sensing (u32), torque_mnm (f64), 2 × u64
        assert_eq!(bytes.len(), 4 + 24 + 3 * 8 + 2 * 4 + 2 * 4 + 8 + 2 * 8);
        assert_eq!(&bytes[20..28], &12_345_678_901_234u64.to_le_bytes());
        let back: MotorState = decode_cdr(&bytes).unwrap_or_default();
        assert_eq!(back.speed_rpm.to_bits(), s.speed_rpm.to_bits());
        assert_eq!(
            (back.applied_rpm, back.rejected_commands, back.header),
            (s.applied_rpm, s.rejected_commands, s.header)
        );
        assert_eq!(
            (back.position_inc, back.sensing, back.torque_mnm),
            (i32::MIN + 5, 1, -12.5)
        );
        // the generated ros2msg schema carries the drive's measurements
        let text = ros2_schema::<MotorState>().text;
        for field in ["int32 position_inc", "uint32 sensing", "float64 torque_mnm"] {
            assert!(text.contains(field), "{field} in {text}");
        }
        let text = ros2_schema::<PlantState>().text;
        for field in ["float64 motor_turns", "float64 motor_torque_mnm"] {
            assert!(text.contains(field), "{field} in {text}");
        }
    }

    #[test]
    fn event_becomes_a_foxglove_log_entry() {
        let mut e = EventLog::new(polyknee_common::msg::event_level::WARNING, "restart motor");
        e.header.stamp_ns = 12_345_000_000_789;
        let l = LogEntry::from(&e);
        assert_eq!(
            (l.timestamp.sec, l.timestamp.nsec, l.level),
            (12_345, 789, 3)
        );
        assert_eq!(l.message, "restart motor");
        let t = InputTiming::from(&InputHealth {
            slack_min_us: i32::MAX,
            ..InputHealth::default()
        });
        assert_eq!(t.slack_min_us, i32::MAX);
        assert_eq!(
            timing_topic("planner", "polyknee/encoder"),
            "/timing/planner/polyknee/encoder"
        );
    }
}
