//! The encoder's per-tick rules in virtual time.

use super::*;
use polyknee_common::msg::{Header, encoder_status};

fn plant(tick: u64, deg: f64, stamp_ns: u64) -> PlantState {
    PlantState {
        header: Header {
            tick,
            stamp_ns,
            ..Header::default()
        },
        encoder_deg: deg,
        ..PlantState::default()
    }
}

/// The encoder angle of knee angle 40°, deg (inside the linkage's range).
fn valid_deg(p: &Profile) -> f64 {
    polyknee_common::kinematics::FourBar::new(&p.kinematics)
        .expect("default linkage")
        .encoder_deg_from_knee_deg(40.0)
        .expect("40° is covered")
}

fn quiet_profile() -> Profile {
    let mut p = Profile::default();
    p.encoder.noise_counts = 0.0;
    p
}

fn node(p: &Profile, lockstep: bool, start_ns: u64) -> EncoderNode {
    let mut n = EncoderNode::new(p, Source::sim(p)).expect("profile");
    let start = RunControl {
        lockstep: u32::from(lockstep),
        start_ns,
        ..RunControl::default()
    };
    n.handle_start(&start, start_ns);
    n
}

fn ticks(n: &mut EncoderNode) -> Vec<u64> {
    std::iter::from_fn(|| n.poll_output())
        .map(|s| s.header.tick)
        .collect()
}

#[test]
fn lockstep_samples_each_plant_tick_once_in_order() {
    let p = quiet_profile();
    let mut n = node(&p, true, 0);
    for t in [0, 1, 1, 0, 2] {
        n.handle_input(plant(t, 150.0, 0), 0);
    }
    n.handle_timeout(u64::MAX / 2);
    assert_eq!(ticks(&mut n), vec![0, 1, 2]);
}

#[test]
fn real_time_samples_on_its_clock_and_skips_an_overrun() {
    let p = quiet_profile();
    let period = p.run.period_ns();
    let t0 = 1_000_000_000;
    let mut n = node(&p, false, t0);
    assert_eq!(n.poll_timeout(), Wake::At { at_ns: t0 + period });
    n.handle_timeout(t0 + period - 1);
    assert!(ticks(&mut n).is_empty(), "not due yet");
    n.handle_input(plant(0, 150.0, t0), t0 + period);
    n.handle_timeout(t0 + period);
    assert_eq!(ticks(&mut n), vec![1]);
    // the pass of tick 2 comes 3.5 periods late: ticks 2..=4 are skipped, 5 is sampled
    n.handle_timeout(t0 + 5 * period + period / 2);
    assert_eq!(ticks(&mut n), vec![5]);
    assert_eq!(n.overruns, 3);
    assert_eq!(
        n.poll_timeout(),
        Wake::At {
            at_ns: t0 + 6 * period
        }
    );
}

#[test]
fn a_silent_plant_gives_no_reading_after_its_deadline() {
    let p = quiet_profile();
    let period = p.run.period_ns();
    let t0 = 1_000_000_000;
    let mut n = node(&p, false, t0);
    n.handle_input(plant(0, valid_deg(&p), t0), t0 + period);
    n.handle_timeout(t0 + period);
    let first = n.poll_output().expect("a sample");
    assert_eq!(first.status, encoder_status::OK);
    // no plant state for a long time: the model-level encoder has nothing to read
    let late = t0 + 200 * period;
    n.handle_timeout(late);
    let s = n.poll_output().expect("a sample");
    assert_ne!(s.status & encoder_status::NO_READING, 0, "{s:?}");
    assert!(n.report().deadline_misses > 0);
    assert!(n.report().faults > 0, "the failed read is counted");
}

#[test]
fn an_injected_freeze_repeats_the_counts_from_its_tick() {
    let mut p = quiet_profile();
    p.inject.faults = vec!["encoder:freeze@0.01".into()];
    let at = (0.01 / p.run.period_s()).round() as u64;
    let mut n = node(&p, true, 0);
    let mut counts = Vec::new();
    for t in 0..at + 5 {
        n.handle_input(plant(t, valid_deg(&p) + t as f64 * 0.5, 0), 0);
        counts.push(n.poll_output().expect("a sample").counts);
    }
    let frozen = &counts[at as usize..];
    assert!(frozen.iter().all(|c| *c == frozen[0]), "{counts:?}");
    assert_ne!(
        counts[0],
        counts[at as usize - 1],
        "moving before the freeze"
    );
}
