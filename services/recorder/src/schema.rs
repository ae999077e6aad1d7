//! What goes into the MCAP file: one channel per topic, its name, its JSON Schema.
//!
//! Every channel uses message encoding `json` and schema encoding `jsonschema`:
//! - data topics: the iceoryx2 topic name (`polyknee/encoder` …), schema `polyknee.<Type>` from
//!   schemars (see [`Recorded`]); the channel's metadata `type_name` is the message's versioned
//!   iceoryx2 type name (`polyknee::EncoderSample/v1`), so a reader can tell an older version;
//! - `/timing/<service>/<topic>`: the timing a service reports for one of its inputs in its
//!   heartbeat ([`InputTiming`]);
//! - `/timing/recorder/<topic>`: the recorder's own receive age of every sample ([`ReceiveAge`]);
//! - `/events`: the supervisor's event log as `foxglove.Log` ([`LogEntry`]), for Foxglove's Log
//!   panel.
//!
//! Schemas are generated with every subschema inlined (no `$ref`): Foxglove's JSON Schema parser
//! reads nested `properties` but does not follow `$ref` into `$defs`.

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, EventLog, HasHeader, Health, MotorCommand, MotorState,
    PlantState, ReferenceSample, RunControl,
};
use polyknee_common::timing::InputHealth;
use polyknee_common::topics;
use schemars::JsonSchema;
use serde::Serialize;

/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Topic of the event log channel.
pub const EVENTS_TOPIC: &str = "/events";
/// Schema name of the event log channel.
pub const LOG_SCHEMA_NAME: &str = "foxglove.Log";
/// Schema name of the `/timing/<service>/<topic>` channels.
pub const INPUT_TIMING_SCHEMA_NAME: &str = "polyknee.InputTiming";
/// Schema name of the `/timing/recorder/<topic>` channels.
pub const RECEIVE_AGE_SCHEMA_NAME: &str = "polyknee.ReceiveAge";
/// Name of the MCAP metadata record with the run's profile, mode, rate and clock offset.
pub const METADATA_NAME: &str = "polyknee";
/// Key of a data channel's metadata entry with the message's versioned type name
/// (`polyknee::EncoderSample/v1`; absent in recordings made before it was recorded).
pub const TYPE_NAME_KEY: &str = "type_name";

/// A sample type recorded on the channel named after its iceoryx2 topic.
pub trait Recorded: Serialize + JsonSchema + HasHeader {
    /// MCAP topic: the iceoryx2 topic name.
    const TOPIC: &'static str;
    /// Schema name: `polyknee.<Type>`.
    const SCHEMA_NAME: &'static str;
    /// The versioned iceoryx2 type name (`polyknee::EncoderSample/v1`), recorded as the
    /// channel's [`TYPE_NAME_KEY`] metadata.
    fn type_name() -> &'static str;
}

macro_rules! recorded {
    ($($t:ty => $topic:expr, $name:literal;)*) => {$(
        impl Recorded for $t {
            const TOPIC: &'static str = $topic.name;
            const SCHEMA_NAME: &'static str = $name;
            fn type_name() -> &'static str {
                // SAFETY: reading the name has no precondition (`unsafe` is on implementing
                // it: the name must identify the layout, which msg.rs's `type_name` does)
                unsafe { <$t as iceoryx2::prelude::ZeroCopySend>::type_name() }
            }
        }
    )*};
}

recorded! {
    EncoderSample => topics::ENCODER, "polyknee.EncoderSample";
    ReferenceSample => topics::REFERENCE, "polyknee.ReferenceSample";
    MotorCommand => topics::MOTOR_COMMAND, "polyknee.MotorCommand";
    MotorState => topics::MOTOR_STATE, "polyknee.MotorState";
    PlantState => topics::PLANT_STATE, "polyknee.PlantState";
    ControllerStatus => topics::CONTROLLER_STATUS, "polyknee.ControllerStatus";
    Health => topics::HEALTH, "polyknee.Health";
    RunControl => topics::RUN_CONTROL, "polyknee.RunControl";
}

/// JSON Schema of `T` (draft 2020-12, subschemas inlined), as bytes for the schema record.
pub fn json_schema<T: JsonSchema>() -> Vec<u8> {
    let schema = schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>();
    // a schemars Schema is a JSON value: serializing it cannot fail
    serde_json::to_vec(&schema).unwrap_or_default()
}

/// Topic of the timing channel of `service`'s input `topic`: `/timing/<service>/<topic>`.
pub fn timing_topic(service: &str, topic: &str) -> String {
    format!("/timing/{service}/{topic}")
}

/// One heartbeat's timing of one subscribed topic of one service (from [`InputHealth`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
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
    /// Smallest deadline slack so far (deadline − gap between two samples), µs; left out until
    /// two samples arrived.
    #[serde(skip_serializing_if = "no_slack_yet")]
    pub slack_min_us: i32,
}

fn no_slack_yet(v: &i32) -> bool {
    *v == i32::MAX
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

/// The recorder's receive age of one sample: receive time − `header.stamp_ns` (in real time
/// it includes the recorder's up to 5 ms between drains).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct ReceiveAge {
    /// The sample's `header.tick`.
    pub tick: u64,
    /// Publish stamp → taken by the recorder, µs.
    pub age_us: f64,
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

    fn no_refs(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Object(m) => !m.contains_key("$ref") && m.values().all(no_refs),
            serde_json::Value::Array(a) => a.iter().all(no_refs),
            _ => true,
        }
    }

    #[test]
    fn schemas_are_inlined_objects_with_the_header() {
        let s: serde_json::Value =
            serde_json::from_slice(&json_schema::<Health>()).unwrap_or_default();
        assert_eq!(s["type"], "object");
        assert!(no_refs(&s), "Foxglove cannot follow $ref: {s}");
        assert_eq!(s["properties"]["header"]["type"], "object");
        assert_eq!(
            s["properties"]["header"]["properties"]["stamp_ns"]["type"],
            "integer"
        );
        assert_eq!(s["properties"]["inputs"]["items"]["type"], "object");
        let log: serde_json::Value = serde_json::from_slice(&log_schema()).unwrap_or_default();
        assert_eq!(log["properties"]["level"]["oneOf"][4]["title"], "ERROR");
        assert_eq!(log["properties"]["level"]["oneOf"][4]["const"], 4);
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
        let v = serde_json::to_value(t).unwrap_or_default();
        assert!(v.get("slack_min_us").is_none());
        assert_eq!(
            timing_topic("planner", "polyknee/encoder"),
            "/timing/planner/polyknee/encoder"
        );
    }
}
