//! The model fed with hand-made samples and heartbeats.

use polyknee_common::msg::{
    Header, Health, MotorState, RunControl, ServiceId, drive_state, run_command, service_state,
};
use polyknee_common::timing::InputHealth;
use polyknee_common::topics;

use super::*;

const MS: u64 = 1_000_000;
const T0: u64 = 10_000 * MS;

fn health(id: ServiceId, pid: u32, stamp_ns: u64) -> Health {
    Health {
        header: Header {
            stamp_ns,
            ..Header::default()
        },
        service: id as u32,
        state: service_state::RUNNING,
        pid,
        ..Health::default()
    }
}

fn reads(topic: &str, misses: u32, slack_min_us: i32) -> InputHealth {
    InputHealth {
        topic: polyknee_common::timing::topic_index(topic),
        misses,
        samples: 10,
        slack_min_us,
        ..InputHealth::default()
    }
}

#[test]
fn rate_samples_age_and_latency_percentiles_per_interval() {
    let mut m = TopModel::new("d", T0);
    // 100 encoder samples every 2 ms; latencies 1..=100 µs
    for k in 0..100u64 {
        let stamp = T0 + k * 2 * MS;
        m.on_sample(topics::ENCODER.name, stamp, stamp + (k + 1) * 1_000);
    }
    let s = m.snapshot(T0 + 200 * MS);
    assert_eq!(s.interval_ms, 200.0);
    assert_eq!(s.topics.len(), 6, "every data topic has a row");
    let enc = &s.topics[0];
    assert_eq!(enc.topic, "polyknee/encoder");
    assert_eq!(enc.rate_hz, 500.0);
    assert_eq!(enc.samples, 100);
    // newest stamp T0 + 198 ms, now T0 + 200 ms
    assert_eq!(enc.age_ms, Some(2.0));
    assert_eq!(enc.latency_p50_us, Some(50.0));
    assert_eq!(enc.latency_p99_us, Some(99.0));
    let reference = &s.topics[1];
    assert_eq!(reference.topic, "polyknee/reference");
    assert_eq!((reference.rate_hz, reference.samples), (0.0, 0));
    assert_eq!((reference.age_ms, reference.latency_p50_us), (None, None));

    // the next interval has no sample: rate 0, total kept, the age grows
    let s = m.snapshot(T0 + 700 * MS);
    let enc = &s.topics[0];
    assert_eq!((enc.rate_hz, enc.samples), (0.0, 100));
    assert_eq!(enc.age_ms, Some(502.0));
    assert_eq!(enc.latency_p50_us, None);
}

#[test]
fn history_from_before_the_start_sets_the_age_only_and_unknown_topics_are_ignored() {
    let mut m = TopModel::new("d", T0);
    m.on_sample(topics::MOTOR_STATE.name, T0 - 3_000 * MS, T0 + MS);
    m.on_sample("polyknee/nope", T0 + MS, T0 + MS);
    m.on_sample("", T0 + MS, T0 + MS);
    let s = m.snapshot(T0 + 100 * MS);
    let motor = s
        .topics
        .iter()
        .find(|t| t.topic == topics::MOTOR_STATE.name)
        .cloned();
    let motor = motor.unwrap_or_else(|| panic!("no motor/state row in {:?}", s.topics));
    assert_eq!((motor.samples, motor.rate_hz), (0, 0.0));
    assert_eq!(motor.age_ms, Some(3_100.0));
    assert_eq!(motor.latency_p99_us, None);
    assert!(s.topics.iter().all(|t| t.samples == 0));
}

#[test]
fn services_liveness_restarts_and_counters() {
    let mut m = TopModel::new("d", T0);
    let mut enc = health(ServiceId::Encoder, 100, T0 + 10 * MS);
    enc.deadline_misses = 3;
    enc.faults = 1;
    enc.published = 250;
    m.on_health(&enc, T0 + 10 * MS);
    m.on_health(
        &health(ServiceId::Controller, 200, T0 + 10 * MS),
        T0 + 10 * MS,
    );
    m.on_health(
        &health(ServiceId::Recorder, 300, T0 + 10 * MS),
        T0 + 10 * MS,
    );
    // the controller restarts (new pid) and beats again; the encoder falls silent
    m.on_health(
        &health(ServiceId::Controller, 201, T0 + 600 * MS),
        T0 + 600 * MS,
    );
    m.on_health(
        &health(ServiceId::Recorder, 300, T0 + 600 * MS),
        T0 + 600 * MS,
    );
    // an unknown id and an unstamped beat (receive time used)
    m.on_health(&health(ServiceId::Planner, 400, 0), T0 + 650 * MS);
    let mut odd = health(ServiceId::Planner, 9, T0 + 650 * MS);
    odd.service = 42;
    m.on_health(&odd, T0 + 650 * MS);

    let s = m.snapshot(T0 + 700 * MS);
    let names: Vec<&str> = s.services.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(
        names,
        ["recorder", "encoder", "planner", "controller", "#42"]
    );
    let enc = &s.services[1];
    assert_eq!(enc.liveness_ms, 690.0);
    assert!(enc.dead, "690 ms without a heartbeat");
    assert_eq!((enc.pid, enc.restarts), (100, 0));
    assert_eq!(
        (enc.deadline_misses, enc.faults, enc.published),
        (3, 1, 250)
    );
    assert_eq!(enc.state, service_state::RUNNING);
    let ctl = &s.services[3];
    assert_eq!((ctl.pid, ctl.restarts, ctl.dead), (201, 1, false));
    assert_eq!(ctl.liveness_ms, 100.0);
    assert_eq!(s.services[2].liveness_ms, 50.0);
    assert_eq!(s.services[0].restarts, 0, "same pid: no restart");
}

#[test]
fn reader_misses_add_up_and_the_smallest_slack_wins() {
    let mut m = TopModel::new("d", T0);
    let mut planner = health(ServiceId::Planner, 1, T0);
    planner.inputs[0] = reads(topics::ENCODER.name, 2, 3_500);
    let mut ctl = health(ServiceId::Controller, 2, T0);
    ctl.inputs = [
        reads(topics::ENCODER.name, 1, 1_200),
        reads(topics::REFERENCE.name, 0, i32::MAX),
    ];
    let mut motor = health(ServiceId::Motor, 3, T0);
    motor.inputs[0] = reads(topics::MOTOR_COMMAND.name, 4, -800);
    for h in [planner, ctl, motor] {
        m.on_health(&h, T0);
    }
    let s = m.snapshot(T0 + 100 * MS);
    let row = |name: &str| {
        s.topics
            .iter()
            .find(|t| t.topic == name)
            .cloned()
            .unwrap_or_else(|| panic!("no row for {name}"))
    };
    let enc = row(topics::ENCODER.name);
    assert_eq!(enc.readers, 2);
    assert_eq!(enc.reader_misses, Some(3));
    assert_eq!(enc.reader_slack_min_us, Some(1_200));
    let reference = row(topics::REFERENCE.name);
    assert_eq!((reference.readers, reference.reader_misses), (1, Some(0)));
    assert_eq!(
        reference.reader_slack_min_us, None,
        "fewer than two samples"
    );
    let cmd = row(topics::MOTOR_COMMAND.name);
    assert_eq!(cmd.reader_slack_min_us, Some(-800));
    let plant = row(topics::PLANT_STATE.name);
    assert_eq!((plant.readers, plant.reader_misses), (0, None));
}

#[test]
fn header_shows_the_newest_run_control_and_drive_state() {
    let mut m = TopModel::new("lab", T0);
    let s = m.snapshot(T0);
    assert_eq!((s.graph, s.drive_state), (None, None));
    assert!(s.services.is_empty());
    assert_eq!(s.interval_ms, 0.0);
    assert!(s.topics.iter().all(|t| t.rate_hz == 0.0));

    m.on_run(&RunControl {
        command: run_command::START,
        lockstep: 1,
        armed: 1,
        ..RunControl::default()
    });
    m.on_motor(&MotorState {
        drive_state: drive_state::HOLDING,
        ..MotorState::default()
    });
    m.set_note("attached");
    let s = m.snapshot(T0 + MS);
    assert_eq!(s.domain, "lab");
    assert_eq!(s.note, "attached");
    assert_eq!(
        s.graph,
        Some(GraphState {
            command: run_command::START,
            lockstep: true,
            armed: true
        })
    );
    assert_eq!(s.drive_state, Some(drive_state::HOLDING));
}
