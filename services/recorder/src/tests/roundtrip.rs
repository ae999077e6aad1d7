//! Write a synthetic run, read it back: channels, schemas, counts, order, values, metadata.

use std::collections::BTreeMap;

use polyknee_common::topics;

use super::TempFile;
use super::synthetic::{self, EVENT_EVERY, HEALTH_EVERY, OFFSET_NS, TICKS};
use crate::read_recording;

const DATA_TOPICS: [(&str, &str); 8] = [
    (topics::ENCODER.name, "polyknee.EncoderSample"),
    (topics::REFERENCE.name, "polyknee.ReferenceSample"),
    (topics::MOTOR_COMMAND.name, "polyknee.MotorCommand"),
    (topics::MOTOR_STATE.name, "polyknee.MotorState"),
    (topics::PLANT_STATE.name, "polyknee.PlantState"),
    (topics::CONTROLLER_STATUS.name, "polyknee.ControllerStatus"),
    (topics::HEALTH.name, "polyknee.Health"),
    (topics::RUN_CONTROL.name, "polyknee.RunControl"),
];

#[test]
fn every_channel_comes_back_with_its_schema_counts_and_values() {
    let f = TempFile::new("roundtrip.mcap");
    let written = synthetic::write(&f.0, 16);
    let rec = read_recording(&f.0).unwrap();
    assert!(!rec.truncated, "a finished file is complete");

    // every channel, with its schema and encodings
    for (topic, schema) in DATA_TOPICS {
        let c = rec
            .channel(topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(c.schema_name, schema);
        let version = c.type_name().unwrap_or_default();
        assert!(
            version.starts_with(&schema.replace('.', "::")) && version.contains("/v"),
            "{topic}: type name `{version}`"
        );
        assert_eq!(
            (c.schema_encoding.as_str(), c.message_encoding.as_str()),
            ("jsonschema", "json")
        );
    }
    assert_eq!(rec.channel("/events").unwrap().schema_name, "foxglove.Log");
    assert_eq!(rec.channel("/events").unwrap().type_name(), None);
    assert_eq!(
        rec.channel("/timing/planner/polyknee/encoder")
            .unwrap()
            .schema_name,
        "polyknee.InputTiming"
    );
    for (topic, _) in &DATA_TOPICS[..6] {
        let t = format!("/timing/recorder/{topic}");
        assert_eq!(rec.channel(&t).unwrap().schema_name, "polyknee.ReceiveAge");
    }
    assert!(
        rec.channel("/timing/recorder/polyknee/health").is_none()
            && rec.channel("/timing/controller/polyknee/encoder").is_none(),
        "only used input slots and data topics get timing channels"
    );

    // counts: as the writer counted, as the loop wrote
    let read: BTreeMap<String, u64> = rec
        .channels
        .iter()
        .map(|c| (c.topic.clone(), c.message_count))
        .collect();
    assert_eq!(read, written);
    assert_eq!(read[topics::ENCODER.name], TICKS);
    assert_eq!(read["/timing/recorder/polyknee/plant/state"], TICKS);
    assert_eq!(read[topics::HEALTH.name], 2 * TICKS / HEALTH_EVERY);
    assert_eq!(
        read["/timing/planner/polyknee/encoder"],
        TICKS / HEALTH_EVERY
    );
    assert_eq!(read["/events"], TICKS / EVENT_EVERY);
    assert_eq!(rec.messages.len() as u64, written.values().sum::<u64>());

    // log times monotonic per channel
    let mut last: BTreeMap<&str, u64> = BTreeMap::new();
    for m in &rec.messages {
        let prev = last.insert(&m.topic, m.log_time_ns).unwrap_or(0);
        assert!(
            m.log_time_ns >= prev,
            "{}: {} after {prev}",
            m.topic,
            m.log_time_ns
        );
    }

    // values equal to what was written
    for (t, m) in rec.messages_on(topics::ENCODER.name).enumerate() {
        let e = synthetic::encoder(t as u64);
        let d = &m.data;
        assert_eq!(m.log_time_ns, e.header.stamp_ns);
        assert_eq!(d["header"]["tick"], e.header.tick);
        assert_eq!(d["header"]["stamp_ns"], e.header.stamp_ns);
        assert_eq!(d["counts"], e.counts);
        assert_eq!(d["knee_deg"].as_f64(), Some(e.knee_deg));
        assert_eq!(d["rod_mm"].as_f64(), Some(e.rod_mm));
    }
    let plant = rec.messages_on(topics::PLANT_STATE.name).next().unwrap();
    assert!(plant.data["p1_bar"].is_null(), "NaN is written as null");
    let age = rec
        .messages_on("/timing/recorder/polyknee/encoder")
        .nth(7)
        .unwrap();
    assert_eq!(
        (age.data["tick"].as_u64(), age.data["age_us"].as_f64()),
        (Some(7), Some(25.0))
    );
    let timing: Vec<_> = rec
        .messages_on("/timing/planner/polyknee/encoder")
        .collect();
    assert!(
        timing[0].data.get("slack_min_us").is_none(),
        "no slack before two samples"
    );
    let h = synthetic::planner_health(HEALTH_EVERY);
    assert_eq!(timing[1].log_time_ns, h.header.stamp_ns);
    assert_eq!(timing[1].data["samples"], h.inputs[0].samples);
    assert_eq!(timing[1].data["age_last_us"], h.inputs[0].age_last_us);
    assert_eq!(timing[1].data["slack_min_us"], h.inputs[0].slack_min_us);
    let ev = rec.messages_on("/events").nth(1).unwrap();
    assert_eq!(ev.data["message"], format!("event at tick {EVENT_EVERY}"));
    assert_eq!(ev.data["level"], 3);
    assert_eq!(ev.data["timestamp"]["sec"], ev.log_time_ns / 1_000_000_000);
    assert_eq!(ev.data["timestamp"]["nsec"], ev.log_time_ns % 1_000_000_000);
    let run = rec.messages_on(topics::RUN_CONTROL.name).nth(2).unwrap();
    assert_eq!(run.data["ack_tick"], 2 * HEALTH_EVERY);

    // the metadata record
    assert_eq!(rec.metadata["profile"], "sim");
    assert_eq!(rec.metadata["mode"], "lockstep");
    assert_eq!(rec.metadata["rate_hz"], "500");
    assert_eq!(rec.metadata["monotonic_to_unix_ns"], OFFSET_NS.to_string());
}

#[test]
fn the_crates_indexed_reader_agrees() {
    // the summary section the mcap crate writes is what Foxglove uses to seek
    let f = TempFile::new("indexed.mcap");
    let written = synthetic::write(&f.0, 16);
    let bytes = std::fs::read(&f.0).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, written.values().sum::<u64>());
    assert!(
        summary.chunk_indexes.len() > 20,
        "16 KiB chunks: many of them"
    );
    let mut n = 0usize;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        m.unwrap();
        n += 1;
    }
    assert_eq!(n as u64, stats.message_count);
}
