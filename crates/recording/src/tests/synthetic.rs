//! A synthetic run: every channel, a few thousand samples, values that encode their tick.

use std::collections::BTreeMap;
use std::path::Path;

use polyknee_common::msg::*;
use polyknee_common::timing::{InputHealth, topic_index};
use polyknee_common::topics;

use crate::schema::Recorded;
use crate::{ProfileInfo, RecorderError, SplitPolicy, SplitRecorder, WriterOptions};

/// Ticks written; data channels get one sample per tick.
pub(crate) const TICKS: u64 = 2000;
/// Heartbeats every this many ticks (two services each time).
pub(crate) const HEALTH_EVERY: u64 = 50;
/// Events every this many ticks.
pub(crate) const EVENT_EVERY: u64 = 400;
/// Offset written in the metadata, ns.
pub(crate) const OFFSET_NS: i128 = 1_700_000_000_123_456_789;

/// CLOCK_MONOTONIC stamp of tick `t`, link `k` of the chain, ns.
pub(crate) fn stamp(t: u64, k: u64) -> u64 {
    5_000_000_000 + t * 2_000_000 + k * 10_000
}

fn header(t: u64, k: u64) -> Header {
    Header {
        seq: t,
        tick: t,
        stamp_ns: stamp(t, k),
    }
}

/// The encoder sample of tick `t`.
pub(crate) fn encoder(t: u64) -> EncoderSample {
    EncoderSample {
        header: header(t, 0),
        counts: (t % 4096) as u32,
        status: 0,
        encoder_deg: 100.0 + t as f64 * 0.25,
        knee_deg: 10.0 + t as f64 * 0.01,
        rod_mm: 150.0 - t as f64 * 0.001,
    }
}

/// The planner's heartbeat at tick `t`, with its encoder input timing.
pub(crate) fn planner_health(t: u64) -> Health {
    let mut inputs = [InputHealth::default(); 2];
    inputs[0] = InputHealth {
        topic: topic_index(topics::ENCODER.name),
        misses: (t / 1000) as u32,
        samples: t,
        deadline_us: 6000,
        age_last_us: 40 + (t % 7) as u32,
        age_max_us: 90,
        slack_min_us: if t == 0 { i32::MAX } else { 3900 },
    };
    Health {
        header: header(t, 9),
        service: ServiceId::Planner as u32,
        state: service_state::RUNNING,
        pid: 42,
        published: t,
        inputs,
        ..Health::default()
    }
}

fn sample<T: Recorded>(rec: &mut SplitRecorder, s: &T) {
    let h = *s.header();
    let ok = rec
        .write(s)
        .and_then(|_| rec.note_receive_age(T::TOPIC, h.tick, h.stamp_ns, h.stamp_ns + 25_000));
    assert!(ok.is_ok(), "write {}: {ok:?}", T::TOPIC);
}

/// The metadata of the synthetic run.
pub(crate) fn info() -> ProfileInfo {
    ProfileInfo {
        profile: "sim".into(),
        mode: "lockstep".into(),
        rate_hz: 500,
        monotonic_to_unix_ns: OFFSET_NS,
    }
}

/// No split, a budget that holds everything.
pub(crate) const ONE_FILE: SplitPolicy = SplitPolicy {
    split_bytes: 0,
    split_ns: 0,
    max_total_bytes: u64::MAX,
};

/// The plant state of tick `t` (a NaN pressure with a payload, an awkward sum).
pub(crate) fn plant(t: u64) -> PlantState {
    PlantState {
        header: header(t, 5),
        p1_bar: f64::from_bits(0x7ff8_0000_0000_0000 | t),
        rod_mm: 0.1 * t as f64 + 0.2,
        ..Default::default()
    }
}

/// Writes the synthetic run to `path` with chunks of `chunk_kib` (indexed), in one file;
/// returns the messages written per topic, as the writer counted them.
pub(crate) fn write(path: &Path, chunk_kib: u64) -> BTreeMap<String, u64> {
    let options = WriterOptions {
        chunk_kib,
        index: true,
    };
    match write_split(path, &options, ONE_FILE) {
        Ok((counts, _)) => counts,
        Err(e) => panic!("write {}: {e}", path.display()),
    }
}

/// Writes the synthetic run starting at `first` with `options` and `policy`; returns the
/// messages written per topic and the number of files.
pub(crate) fn write_split(
    first: &Path,
    options: &WriterOptions,
    policy: SplitPolicy,
) -> Result<(BTreeMap<String, u64>, u32), RecorderError> {
    let mut rec = SplitRecorder::create(first, options, &info(), policy)?;
    write_ticks(&mut rec);
    let files = rec.part() + 1;
    let total = rec.finish()?;
    let out = read_counts(first);
    if crate::parts_of(first).len() as u32 == files {
        assert_eq!(out.values().sum::<u64>(), total, "as the writer counted");
    }
    Ok((out, files))
}

/// Messages per topic over every file of the recording starting at `first`.
pub(crate) fn read_counts(first: &Path) -> BTreeMap<String, u64> {
    let rec = match crate::read_recordings(&crate::parts_of(first)) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    };
    rec.channels
        .iter()
        .map(|c| (c.topic.clone(), c.message_count))
        .collect()
}

fn write_ticks(rec: &mut SplitRecorder) {
    for t in 0..TICKS {
        sample(rec, &encoder(t));
        sample(
            rec,
            &ReferenceSample {
                header: header(t, 1),
                t_s: t as f64 * 0.002,
                knee_deg: 40.0,
                ..ReferenceSample::default()
            },
        );
        sample(
            rec,
            &ControllerStatus {
                header: header(t, 2),
                s: -(t as f64),
                ..Default::default()
            },
        );
        sample(
            rec,
            &MotorCommand {
                header: header(t, 3),
                ..MotorCommand::run(t, t as f64)
            },
        );
        sample(
            rec,
            &MotorState {
                header: header(t, 4),
                speed_rpm: t as f64,
                ..Default::default()
            },
        );
        sample(rec, &plant(t));
        if t % HEALTH_EVERY == 0 {
            let controller = Health {
                header: header(t, 8),
                service: ServiceId::Controller as u32,
                ..Health::default()
            };
            for h in [controller, planner_health(t)] {
                assert!(rec.write_health(&h).is_ok());
            }
            let run = RunControl {
                header: header(t, 7),
                command: run_command::START,
                ack_tick: t,
                ..Default::default()
            };
            assert!(rec.write(&run).is_ok());
        }
        if t % EVENT_EVERY == 0 {
            let mut e = EventLog::new(event_level::WARNING, &format!("event at tick {t}"));
            e.header = header(t, 6);
            assert!(rec.write_event(&e).is_ok());
        }
    }
}
