//! The controller's per-tick rules in virtual time.

use super::*;
use polyknee_common::msg::{Header, encoder_status};

fn header(tick: u64) -> Header {
    Header {
        tick,
        ..Header::default()
    }
}

fn enc(tick: u64) -> ControllerInput {
    ControllerInput::Encoder(EncoderSample {
        header: header(tick),
        counts: 6000 + tick as u32,
        status: encoder_status::OK,
        rod_mm: 60.0,
        knee_deg: 45.0,
        ..EncoderSample::default()
    })
}

fn reference(tick: u64) -> ControllerInput {
    ControllerInput::Reference(ReferenceSample {
        header: header(tick),
        knee_deg: 45.0,
        rod_mm: 61.0,
        ..ReferenceSample::default()
    })
}

fn outputs(n: &mut ControllerNode) -> Vec<ControllerOutput> {
    std::iter::from_fn(|| n.poll_output()).collect()
}

/// `(is_status, tick)` of each output, in order.
fn order(out: &[ControllerOutput]) -> Vec<(bool, u64)> {
    out.iter()
        .map(|o| match o {
            ControllerOutput::Status(s) => (true, s.header.tick),
            ControllerOutput::Command(c) => (false, c.header.tick),
        })
        .collect()
}

fn lockstep_node(profile: &Profile) -> ControllerNode {
    let mut n = ControllerNode::new(profile).expect("profile");
    let start = RunControl {
        lockstep: 1,
        ..RunControl::default()
    };
    n.handle_start(&start, 0);
    n
}

#[test]
fn a_pair_of_one_tick_steps_once_status_before_command() {
    let mut n = lockstep_node(&Profile::default());
    n.handle_input(enc(0), 10);
    assert!(outputs(&mut n).is_empty(), "no reference of tick 0 yet");
    n.handle_input(reference(0), 20);
    assert_eq!(order(&outputs(&mut n)), vec![(true, 0), (false, 0)]);
    // the same tick again, and a reference of a tick with no measurement: nothing
    n.handle_input(enc(0), 30);
    n.handle_input(reference(0), 30);
    n.handle_input(reference(2), 30);
    assert!(outputs(&mut n).is_empty());
    n.handle_input(enc(2), 40);
    assert_eq!(order(&outputs(&mut n)), vec![(true, 2), (false, 2)]);
    assert_eq!(n.report().tick, 2);
}

#[test]
fn lockstep_never_holds_for_a_late_input() {
    let mut n = lockstep_node(&Profile::default());
    n.handle_input(enc(0), 0);
    n.handle_input(reference(0), 0);
    outputs(&mut n);
    n.handle_timeout(60_000_000_000);
    assert!(outputs(&mut n).is_empty());
    assert_eq!(n.report().deadline_misses, 0);
}

#[test]
fn real_time_holds_once_per_missed_deadline_command_before_status() {
    let p = Profile::default();
    let period = p.run.period_ns();
    let mut n = ControllerNode::new(&p).expect("profile");
    let start = RunControl {
        lockstep: 0,
        start_ns: 1_000_000_000,
        ..RunControl::default()
    };
    n.handle_start(&start, start.start_ns);
    let Wake::Input { within_ns, .. } = n.poll_timeout() else {
        panic!("a reader waits on its inputs");
    };
    let due = start.start_ns + period;
    n.handle_timeout(due + within_ns);
    assert!(outputs(&mut n).is_empty(), "not late yet at the deadline");
    n.handle_timeout(due + within_ns + 1);
    assert_eq!(order(&outputs(&mut n)), vec![(false, 0), (true, 0)]);
    // one hold per deadline
    n.handle_timeout(due + within_ns + 2);
    assert!(outputs(&mut n).is_empty());
    n.handle_timeout(due + 2 * within_ns + 2);
    assert_eq!(outputs(&mut n).len(), 2);
    assert!(n.report().deadline_misses > 0);
}

#[test]
fn injected_nan_reaches_the_command_from_its_tick() {
    let mut p = Profile::default();
    p.inject.faults = vec!["controller:nan@0.004".into()];
    let at = (0.004 / p.run.period_s()).round() as u64;
    let mut n = lockstep_node(&p);
    for k in 0..=at {
        n.handle_input(enc(k), k);
        n.handle_input(reference(k), k);
        for o in outputs(&mut n) {
            if let ControllerOutput::Command(c) = o {
                assert_eq!(c.speed_rpm.is_nan(), k >= at, "tick {k}: {c:?}");
            }
        }
    }
}

#[test]
fn the_final_hold_follows_the_last_step_and_nothing_after() {
    let mut n = lockstep_node(&Profile::default());
    n.handle_input(enc(0), 0);
    n.handle_input(reference(0), 0);
    outputs(&mut n);
    // a pair that arrived but was not yet decided when STOP came
    n.handle_input(enc(1), 1);
    n.handle_input(reference(1), 1);
    n.handle_stop(2);
    let out = outputs(&mut n);
    assert_eq!(order(&out), vec![(false, 1)]);
    let ControllerOutput::Command(c) = out[0] else {
        panic!("a command");
    };
    assert_eq!(c.speed_rpm, 0.0);
    assert!(outputs(&mut n).is_empty());
}
