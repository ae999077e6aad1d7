//! Write a synthetic run, read it back: channels, schemas, counts, order, values (bit for bit
//! from CDR), metadata; and the JSON recordings made before CDR.

use std::collections::BTreeMap;

use polyknee_common::topics;

use polyknee_common::msg::{EncoderSample, PlantState};

use super::TempFile;
use super::synthetic::{self, EVENT_EVERY, HEALTH_EVERY, OFFSET_NS, TICKS};
use crate::schema::Recorded;
use crate::{decode, read_recording, visit_recording};

const DATA_TOPICS: [(&str, &str); 8] = [
    (topics::ENCODER.name, "polyknee/msg/EncoderSample"),
    (topics::REFERENCE.name, "polyknee/msg/ReferenceSample"),
    (topics::MOTOR_COMMAND.name, "polyknee/msg/MotorCommand"),
    (topics::MOTOR_STATE.name, "polyknee/msg/MotorState"),
    (topics::PLANT_STATE.name, "polyknee/msg/PlantState"),
    (
        topics::CONTROLLER_STATUS.name,
        "polyknee/msg/ControllerStatus",
    ),
    (topics::HEALTH.name, "polyknee/msg/Health"),
    (topics::RUN_CONTROL.name, "polyknee/msg/RunControl"),
];

/// Seconds of log time the synthetic run spans, rounded up: one receive-age message each.
const AGE_INTERVALS: u64 = TICKS * 2_000_000 / crate::writer::TIMING_INTERVAL_NS;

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
            version.starts_with(&schema.replace("/msg/", "::")) && version.contains("/v"),
            "{topic}: type name `{version}`"
        );
        assert_eq!(
            (c.schema_encoding.as_str(), c.message_encoding.as_str()),
            ("ros2msg", "cdr")
        );
    }
    assert_eq!(rec.channel("/events").unwrap().schema_name, "foxglove.Log");
    assert_eq!(rec.channel("/events").unwrap().message_encoding, "json");
    assert_eq!(rec.channel("/events").unwrap().type_name(), None);
    assert_eq!(
        rec.channel("/timing/planner/polyknee/encoder")
            .unwrap()
            .schema_name,
        "polyknee/msg/InputTiming"
    );
    for (topic, _) in &DATA_TOPICS[..6] {
        let t = format!("/timing/recorder/{topic}");
        assert_eq!(
            rec.channel(&t).unwrap().schema_name,
            "polyknee/msg/ReceiveAges"
        );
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
    assert_eq!(
        read["/timing/recorder/polyknee/plant/state"], AGE_INTERVALS,
        "one receive-age message per second, not one per sample"
    );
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
    assert!(plant.data["p1_bar"].is_null(), "NaN reads as JSON null");
    let ages: Vec<_> = rec
        .messages_on("/timing/recorder/polyknee/encoder")
        .collect();
    let per = TICKS / AGE_INTERVALS;
    let a = &ages[1].data;
    assert_eq!(
        (
            a["first_tick"].as_u64(),
            a["last_tick"].as_u64(),
            a["samples"].as_u64()
        ),
        (Some(per), Some(2 * per - 1), Some(per))
    );
    assert_eq!(a["missing_ticks"], 0);
    for k in ["age_min_us", "age_mean_us", "age_max_us"] {
        assert_eq!(a[k].as_f64(), Some(25.0), "{k}");
    }
    assert_eq!(ages[1].log_time_ns, synthetic::stamp(2 * per - 1, 0));
    let timing: Vec<_> = rec
        .messages_on("/timing/planner/polyknee/encoder")
        .collect();
    assert_eq!(
        timing[0].data["slack_min_us"],
        i32::MAX,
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
    assert_eq!(rec.metadata["part"], "0");
}

#[test]
fn typed_samples_come_back_bit_for_bit_nan_payloads_included() {
    let f = TempFile::new("typed.mcap");
    synthetic::write(&f.0, 64);
    let (mut enc, mut plant) = (0u64, 0u64);
    let outline = visit_recording(&f.0, |m| {
        match m.channel.topic.as_str() {
            t if t == EncoderSample::TOPIC => {
                assert_eq!(decode::<EncoderSample>(&m)?, synthetic::encoder(enc));
                enc += 1;
            }
            t if t == PlantState::TOPIC => {
                let got: PlantState = decode(&m)?;
                let want = synthetic::plant(plant);
                assert_eq!(got.p1_bar.to_bits(), want.p1_bar.to_bits());
                assert_eq!(got.rod_mm.to_bits(), want.rod_mm.to_bits());
                assert_eq!(got.header, want.header);
                plant += 1;
            }
            _ => {}
        }
        Ok(())
    })
    .unwrap();
    assert_eq!((enc, plant), (TICKS, TICKS));
    assert!(!outline.truncated);
    // a sample decoded as another type is an error naming the file and the topic
    let mut wrong = None;
    let _ = visit_recording(&f.0, |m| {
        if m.channel.topic == EncoderSample::TOPIC && wrong.is_none() {
            wrong = Some(decode::<polyknee_common::msg::Health>(&m).map(|_| ()));
        }
        Ok(())
    });
    let e = wrong.unwrap().unwrap_err().to_string();
    assert!(e.contains("polyknee/encoder") && e.contains("cdr"), "{e}");
}

#[test]
fn a_json_recording_from_before_cdr_still_reads() {
    // a lockstep recording written with JSON messages and JSON Schemas, before CDR (the
    // replay data's recording until it was recorded again)
    let old = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/recorder/json-before-cdr.mcap");
    let rec = read_recording(&old).unwrap();
    let enc = rec.channel(topics::ENCODER.name).unwrap();
    assert_eq!(
        (enc.message_encoding.as_str(), enc.schema_name.as_str()),
        ("json", EncoderSample::SCHEMA_NAME)
    );
    assert!(EncoderSample::names_schema(&enc.schema_name));
    assert!(enc.message_count > 800);
    let first = rec.messages_on(topics::ENCODER.name).next().unwrap();
    assert!(first.data["knee_deg"].is_f64());
    let mut n = 0u64;
    visit_recording(&old, |m| {
        if m.channel.topic == EncoderSample::TOPIC {
            let s: EncoderSample = decode(&m)?;
            assert!(s.knee_deg.is_finite());
            n += 1;
        }
        Ok(())
    })
    .unwrap();
    assert_eq!(n, enc.message_count);
}

#[test]
fn the_crates_indexed_reader_agrees() {
    // the summary section the mcap crate writes is what Foxglove uses to seek
    let f = TempFile::new("indexed.mcap");
    let written = synthetic::write(&f.0, 16);
    let bytes = std::fs::read(&f.0).unwrap();
    crates_reader_agrees(&bytes, &written, true);
    // without indexes: the summary has no chunk index, a linear reader reads everything
    let f = TempFile::new("unindexed.mcap");
    let options = crate::WriterOptions {
        chunk_kib: 16,
        index: false,
    };
    let (written, _) = synthetic::write_split(&f.0, &options, synthetic::ONE_FILE).unwrap();
    crates_reader_agrees(&std::fs::read(&f.0).unwrap(), &written, false);
}

fn crates_reader_agrees(bytes: &[u8], written: &BTreeMap<String, u64>, indexed: bool) {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, written.values().sum::<u64>());
    if indexed {
        assert!(
            summary.chunk_indexes.len() > 20,
            "16 KiB chunks: many of them"
        );
    } else {
        assert!(summary.chunk_indexes.is_empty());
    }
    assert_eq!(summary.channels.len(), written.len());
    let mut n = 0usize;
    for m in mcap::MessageStream::new(bytes).unwrap() {
        m.unwrap();
        n += 1;
    }
    assert_eq!(n as u64, stats.message_count);
}
