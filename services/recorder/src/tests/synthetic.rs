//! A synthetic run: every channel, a few thousand samples, values that encode their tick.

use std::collections::BTreeMap;
use std::path::Path;

use polyknee_common::msg::*;
use polyknee_common::timing::{InputHealth, topic_index};
use polyknee_common::topics;

use crate::schema::Recorded;
use crate::{McapRecorder, ProfileInfo};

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

fn sample<T: Recorded>(rec: &mut McapRecorder, s: &T) {
    let h = *s.header();
    let ok = rec
        .write(s)
        .and_then(|_| rec.write_receive_age(T::TOPIC, h.tick, h.stamp_ns, h.stamp_ns + 25_000));
    assert!(ok.is_ok(), "write {}: {ok:?}", T::TOPIC);
}

/// Writes the synthetic run to `path` with chunks of `chunk_kib`; returns the messages written
/// per topic, as the writer counted them.
pub(crate) fn write(path: &Path, chunk_kib: u64) -> BTreeMap<String, u64> {
    let info = ProfileInfo {
        profile: "sim".into(),
        mode: "lockstep".into(),
        rate_hz: 500,
        monotonic_to_unix_ns: OFFSET_NS,
    };
    let mut rec = match McapRecorder::create(path, chunk_kib, &info) {
        Ok(r) => r,
        Err(e) => panic!("create: {e}"),
    };
    for t in 0..TICKS {
        sample(&mut rec, &encoder(t));
        sample(
            &mut rec,
            &ReferenceSample {
                header: header(t, 1),
                t_s: t as f64 * 0.002,
                knee_deg: 40.0,
                ..ReferenceSample::default()
            },
        );
        sample(
            &mut rec,
            &ControllerStatus {
                header: header(t, 2),
                s: -(t as f64),
                ..Default::default()
            },
        );
        sample(
            &mut rec,
            &MotorCommand {
                header: header(t, 3),
                ..MotorCommand::run(t, t as f64)
            },
        );
        sample(
            &mut rec,
            &MotorState {
                header: header(t, 4),
                speed_rpm: t as f64,
                ..Default::default()
            },
        );
        sample(
            &mut rec,
            &PlantState {
                header: header(t, 5),
                p1_bar: f64::NAN,
                ..Default::default()
            },
        );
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
    match rec.finish() {
        Ok(counts) => counts.into_iter().map(|c| (c.topic, c.messages)).collect(),
        Err(e) => panic!("finish: {e}"),
    }
}
