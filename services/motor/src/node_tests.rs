//! The motor's per-tick rules in virtual time (model-level drive).

use super::*;
use crate::backend::SimMotor;
use polyknee_common::msg::{Header, drive_state};

fn command(tick: u64, rpm: f64) -> MotorInput {
    MotorInput::Command(MotorCommand::run(tick, rpm))
}

fn knee(tick: u64, deg: f64) -> MotorInput {
    MotorInput::Encoder(EncoderSample {
        header: Header {
            tick,
            ..Header::default()
        },
        status: encoder_status::OK,
        knee_deg: deg,
        ..EncoderSample::default()
    })
}

fn node(lockstep: bool, start_ns: u64) -> (MotorNode<SimMotor>, Profile) {
    let p = Profile::default();
    let mut n = MotorNode::new(&p, SimMotor::of_profile(&p));
    let start = RunControl {
        lockstep: u32::from(lockstep),
        start_ns,
        armed: 1,
        ..RunControl::default()
    };
    n.handle_start(&start, start_ns);
    n.handle_control(&start, start_ns);
    (n, p)
}

fn states(n: &mut MotorNode<SimMotor>) -> Vec<MotorState> {
    std::iter::from_fn(|| n.poll_output()).collect()
}

#[test]
fn lockstep_one_period_per_new_command_in_order() {
    let (mut n, _) = node(true, 0);
    for (t, rpm) in [(0, 100.0), (1, 200.0), (1, 900.0), (0, 900.0), (2, 300.0)] {
        n.handle_input(command(t, rpm), 0);
    }
    let s = states(&mut n);
    let ticks: Vec<u64> = s.iter().map(|s| s.header.tick).collect();
    assert_eq!(ticks, vec![0, 1, 2]);
    assert!(s.iter().all(|s| s.applied_rpm < 900.0), "{s:?}");
    assert_eq!(n.report().tick, 2);
}

#[test]
fn unarmed_every_command_is_a_hold() {
    let (mut n, _) = node(true, 0);
    let disarm = RunControl {
        lockstep: 1,
        armed: 0,
        ..RunControl::default()
    };
    n.handle_control(&disarm, 0);
    n.handle_input(command(0, 500.0), 0);
    let s = states(&mut n);
    assert_eq!(s[0].applied_rpm, 0.0, "{s:?}");
    assert_eq!(n.core.guard.unarmed_holds, 1);
}

#[test]
fn lockstep_guard_sees_the_knee_angle_of_the_commands_own_tick() {
    let (mut n, p) = node(true, 0);
    // a newer sample beyond the range of motion must not hold the command of tick 0
    let beyond = p.safety.soft_min_knee_deg - 10.0;
    n.handle_input(knee(0, 40.0), 0);
    n.handle_input(knee(1, beyond), 0);
    n.handle_input(command(0, 100.0), 0);
    let s = states(&mut n);
    assert!(s[0].applied_rpm > 0.0, "{s:?}");
    assert_eq!(n.core.guard.rom_holds, 0);
}

#[test]
fn real_time_holds_a_command_past_its_deadline() {
    let t0 = 1_000_000_000;
    let (mut n, p) = node(false, t0);
    let period = p.run.period_ns();
    let mut c = MotorCommand::run(1, 200.0);
    c.header.stamp_ns = t0 + period;
    n.handle_input(MotorInput::Command(c), t0 + period);
    n.handle_timeout(t0 + period);
    let first = states(&mut n);
    assert!(first[0].applied_rpm > 0.0, "{first:?}");
    // silence well past the command's deadline: a hold
    let late = t0 + period * (2 + 2 * p.safety.command_deadline_periods);
    n.handle_timeout(late);
    let s = states(&mut n);
    assert_eq!(s.len(), 1);
    assert!(s[0].applied_rpm < first[0].applied_rpm, "{s:?}");
    assert!(n.report().deadline_misses > 0);
}

#[test]
fn the_final_period_holds_after_the_last_command() {
    let (mut n, _) = node(true, 0);
    n.handle_input(command(0, 300.0), 0);
    states(&mut n);
    n.handle_input(command(1, 300.0), 0);
    // STOP before the pass applied it: the pending command is dropped
    n.handle_stop(0);
    let s = states(&mut n);
    assert_eq!(s.len(), 1, "{s:?}");
    assert_eq!(s[0].header.tick, 1);
    assert_eq!(s[0].applied_rpm, 0.0);
    assert_ne!(s[0].drive_state, drive_state::FAULT);
}

/// A drive whose answer comes only when the test says so (a TPDO over CAN in lockstep).
#[derive(Default)]
struct LateDrive {
    applied: Vec<f64>,
    answered: usize,
    answers_due: usize,
    shut_down_after: Option<usize>,
}

impl crate::backend::MotorBackend for LateDrive {
    fn apply(
        &mut self,
        _now_ns: u64,
        speed_rpm: f64,
        _enabled: bool,
        _dt_s: f64,
    ) -> Option<crate::backend::DriveReport> {
        self.applied.push(speed_rpm);
        None
    }
    fn poll_answer(&mut self) -> Option<crate::backend::DriveReport> {
        (self.answered < self.answers_due).then(|| {
            self.answered += 1;
            crate::backend::DriveReport {
                speed_start_rpm: 0.0,
                speed_rpm: 0.0,
                fault_code: 0,
                drive_state: Some(drive_state::RUNNING),
                position_inc: None,
                torque_mnm: None,
            }
        })
    }
    fn shutdown(&mut self) {
        self.shut_down_after = Some(self.answered);
    }
}

#[test]
fn a_period_awaiting_its_drives_answer_holds_the_next_back_and_asks_for_the_device() {
    let p = Profile::default();
    let mut n = MotorNode::new(&p, LateDrive::default());
    let start = RunControl {
        lockstep: 1,
        armed: 1,
        ..RunControl::default()
    };
    n.handle_start(&start, 0);
    n.handle_input(command(0, 100.0), 0);
    n.handle_input(command(1, 100.0), 0);
    assert!(
        n.poll_output().is_none(),
        "the answer of tick 0 is still to come"
    );
    assert!(matches!(n.poll_timeout(), Wake::Device { .. }));
    assert_eq!(n.core.backend().applied.len(), 1, "tick 1 waits for tick 0");
    n.core.backend_mut().answers_due = 1;
    assert_eq!(n.poll_output().map(|s| s.header.tick), Some(0));
    assert!(
        n.poll_output().is_none(),
        "tick 1 now awaits its own answer"
    );
    assert_eq!(n.core.backend().applied.len(), 2);
    // STOP while tick 1 is awaited: its state, then the hold, then the drive is left safe
    n.handle_stop(0);
    n.core.backend_mut().answers_due = 2;
    assert_eq!(n.poll_output().map(|s| s.header.tick), Some(1));
    assert!(n.poll_output().is_none(), "the hold awaits its answer");
    assert_eq!(n.core.backend().shut_down_after, None);
    n.core.backend_mut().answers_due = 3;
    let hold = n.poll_output().expect("the hold's state");
    assert_eq!((hold.header.tick, hold.applied_rpm), (2, 0.0));
    assert_eq!(
        n.core.backend().shut_down_after,
        None,
        "not before the hold is out"
    );
    assert!(n.poll_output().is_none());
    assert_eq!(n.core.backend().shut_down_after, Some(3));
    assert!(!matches!(n.poll_timeout(), Wake::Device { .. }));
}
