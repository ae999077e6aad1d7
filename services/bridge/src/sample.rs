//! What the bridge forwards: one channel per recorded topic, with the recording's name, schema
//! and JSON fields, so a Foxglove layout made on a recording works on the live view.
//!
//! The channel names, schema names, type names and the event log's `foxglove.Log` come from
//! polyknee-recorder's [`schema`](polyknee_recording::schema) module (one source for both). The
//! messages are the samples serialized with serde, the fields the recording's channels carry
//! (the recording encodes them in CDR since issue 11; the field names, and so a layout's
//! message paths, are the same), with the JSON Schema that schemars derives from the same types
//! ([`json_schema`], what recordings before CDR carried).

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, EventLog, HasHeader, Health, MotorCommand, MotorState,
    PlantState, ReferenceSample,
};
use polyknee_recording::schema::{self, LogEntry, Recorded};
use schemars::JsonSchema;

/// One forwarded channel: name, schema and versioned type name.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelSpec {
    /// Channel name: the iceoryx2 topic (`polyknee/encoder`) or `/events`.
    pub topic: &'static str,
    /// Schema name (`polyknee.EncoderSample`, `foxglove.Log`).
    pub schema_name: &'static str,
    /// JSON Schema, draft 2020-12, subschemas inlined.
    pub schema: Vec<u8>,
    /// The versioned iceoryx2 type name (`polyknee::EncoderSample/v1`); empty for `/events`.
    pub type_name: &'static str,
}

/// Message encoding of every forwarded channel.
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of every forwarded channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// JSON Schema of `T` (draft 2020-12, every subschema inlined: Foxglove's JSON Schema reader
/// does not follow `$ref`), as the recordings before CDR carried it.
pub fn json_schema<T: JsonSchema>() -> Vec<u8> {
    let schema = schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>();
    // a schemars Schema is a JSON value: serializing it cannot fail
    serde_json::to_vec(&schema).unwrap_or_default()
}

fn spec<T: Recorded + JsonSchema>() -> ChannelSpec {
    ChannelSpec {
        topic: T::TOPIC,
        schema_name: T::SCHEMA_NAME,
        schema: json_schema::<T>(),
        type_name: T::type_name(),
    }
}

/// Every forwarded channel, in [`Sample::channel`] order.
pub fn channels() -> Vec<ChannelSpec> {
    vec![
        spec::<EncoderSample>(),
        spec::<ReferenceSample>(),
        spec::<MotorCommand>(),
        spec::<MotorState>(),
        spec::<PlantState>(),
        spec::<ControllerStatus>(),
        spec::<Health>(),
        ChannelSpec {
            topic: schema::EVENTS_TOPIC,
            schema_name: schema::LOG_SCHEMA_NAME,
            schema: schema::log_schema(),
            type_name: "",
        },
    ]
}

/// A sample on its way to the network side (a copy: the iceoryx2 sample is released at once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sample {
    /// `polyknee/encoder`.
    Encoder(EncoderSample),
    /// `polyknee/reference`.
    Reference(ReferenceSample),
    /// `polyknee/motor/command`.
    MotorCommand(MotorCommand),
    /// `polyknee/motor/state`.
    MotorState(MotorState),
    /// `polyknee/plant/state`.
    PlantState(PlantState),
    /// `polyknee/controller/status`.
    ControllerStatus(ControllerStatus),
    /// `polyknee/health`.
    Health(Health),
    /// `polyknee/events`, forwarded on `/events` as `foxglove.Log`.
    Event(EventLog),
}

impl Sample {
    /// Index of its channel in [`channels`].
    pub fn channel(&self) -> usize {
        match self {
            Sample::Encoder(_) => 0,
            Sample::Reference(_) => 1,
            Sample::MotorCommand(_) => 2,
            Sample::MotorState(_) => 3,
            Sample::PlantState(_) => 4,
            Sample::ControllerStatus(_) => 5,
            Sample::Health(_) => 6,
            Sample::Event(_) => 7,
        }
    }

    /// The log time: the sample's `header.stamp_ns` (CLOCK_MONOTONIC), as in the recording.
    pub fn log_time_ns(&self) -> u64 {
        match self {
            Sample::Encoder(s) => s.header().stamp_ns,
            Sample::Reference(s) => s.header().stamp_ns,
            Sample::MotorCommand(s) => s.header().stamp_ns,
            Sample::MotorState(s) => s.header().stamp_ns,
            Sample::PlantState(s) => s.header().stamp_ns,
            Sample::ControllerStatus(s) => s.header().stamp_ns,
            Sample::Health(s) => s.header().stamp_ns,
            Sample::Event(s) => s.header().stamp_ns,
        }
    }

    /// The JSON message, with the recording's fields.
    pub fn json(&self) -> Vec<u8> {
        // serializing these plain structs cannot fail (no maps with non-string keys); an
        // empty message would show as an error in the viewer, not disturb anything
        match self {
            Sample::Encoder(s) => serde_json::to_vec(s),
            Sample::Reference(s) => serde_json::to_vec(s),
            Sample::MotorCommand(s) => serde_json::to_vec(s),
            Sample::MotorState(s) => serde_json::to_vec(s),
            Sample::PlantState(s) => serde_json::to_vec(s),
            Sample::ControllerStatus(s) => serde_json::to_vec(s),
            Sample::Health(s) => serde_json::to_vec(s),
            Sample::Event(e) => serde_json::to_vec(&LogEntry::from(e)),
        }
        .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::Header;

    #[test]
    fn channels_are_the_recordings() {
        let c = channels();
        let names: Vec<&str> = c.iter().map(|c| c.topic).collect();
        assert_eq!(
            names,
            [
                "polyknee/encoder",
                "polyknee/reference",
                "polyknee/motor/command",
                "polyknee/motor/state",
                "polyknee/plant/state",
                "polyknee/controller/status",
                "polyknee/health",
                "/events"
            ]
        );
        assert_eq!(c[0].schema, json_schema::<EncoderSample>());
        let s: serde_json::Value = serde_json::from_slice(&c[0].schema).unwrap_or_default();
        assert_eq!(
            s["properties"]["header"]["properties"]["tick"]["type"],
            "integer"
        );
        assert_eq!(c[0].schema_name, "polyknee.EncoderSample");
        assert_eq!(c[0].type_name, "polyknee::EncoderSample/v1");
        assert_eq!(c[7].schema_name, "foxglove.Log");
        let samples = [
            Sample::Encoder(EncoderSample::default()),
            Sample::Reference(ReferenceSample::default()),
            Sample::MotorCommand(MotorCommand::default()),
            Sample::MotorState(MotorState::default()),
            Sample::PlantState(PlantState::default()),
            Sample::ControllerStatus(ControllerStatus::default()),
            Sample::Health(Health::default()),
            Sample::Event(EventLog::new(2, "x")),
        ];
        for (i, s) in samples.iter().enumerate() {
            assert_eq!(s.channel(), i);
        }
    }

    #[test]
    fn messages_carry_the_recordings_fields() {
        let s = Sample::Encoder(EncoderSample {
            header: Header {
                seq: 1,
                tick: 42,
                stamp_ns: 7,
            },
            knee_deg: 12.5,
            ..EncoderSample::default()
        });
        let v: serde_json::Value = serde_json::from_slice(&s.json()).unwrap_or_default();
        assert_eq!(v["header"]["tick"], 42);
        assert_eq!(v["knee_deg"], 12.5);
        assert_eq!(s.log_time_ns(), 7);
        let mut e = EventLog::new(3, "operator stop");
        e.header.stamp_ns = 1_500_000_000;
        let v: serde_json::Value =
            serde_json::from_slice(&Sample::Event(e).json()).unwrap_or_default();
        assert_eq!(v["message"], "operator stop");
        assert_eq!(v["timestamp"]["sec"], 1);
    }
}
