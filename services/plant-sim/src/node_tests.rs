//! Plant-sim's per-tick rules in virtual time (no simulated devices).

use super::*;
use polyknee_common::msg::Header;

fn motor(tick: u64, rpm: f64) -> MotorState {
    MotorState {
        header: Header {
            tick,
            ..Header::default()
        },
        speed_start_rpm: rpm,
        speed_rpm: rpm,
        ..MotorState::default()
    }
}

fn node(lockstep: bool, start_ns: u64, end_tick: u64) -> PlantNode<NoDevices> {
    let p = Profile::default();
    let core = PlantSimCore::new(&p).expect("default profile");
    let mut n = PlantNode::new(&p, core, NoDevices);
    let start = RunControl {
        lockstep: u32::from(lockstep),
        start_ns,
        end_tick,
        ..RunControl::default()
    };
    n.handle_start(&start, start_ns);
    n
}

fn ticks(n: &mut PlantNode<NoDevices>) -> Vec<u64> {
    std::iter::from_fn(|| n.poll_output())
        .map(|s| s.header.tick)
        .collect()
}

fn ack(n: &mut PlantNode<NoDevices>, tick: u64) {
    let run = RunControl {
        lockstep: 1,
        ack_tick: tick,
        ..RunControl::default()
    };
    n.handle_control(&run, 0);
}

#[test]
fn lockstep_advances_on_the_motor_state_of_its_own_tick_only() {
    let mut n = node(true, 0, 100);
    assert_eq!(ticks(&mut n), vec![0], "the state at START");
    n.handle_input(motor(3, 100.0), 0);
    n.handle_input(motor(0, 100.0), 0);
    n.handle_input(motor(0, 100.0), 0);
    assert_eq!(ticks(&mut n), vec![1]);
    n.handle_input(motor(1, 100.0), 0);
    assert_eq!(ticks(&mut n), vec![2]);
}

#[test]
fn lockstep_waits_for_the_recorder_past_its_window() {
    let mut n = node(true, 0, 1000);
    ticks(&mut n);
    let window = topics::LOCKSTEP_WINDOW_TICKS;
    for k in 0..window {
        n.handle_input(motor(k, 50.0), 0);
        assert_eq!(ticks(&mut n), vec![k + 1]);
    }
    n.handle_input(motor(window, 50.0), 0);
    assert!(
        ticks(&mut n).is_empty(),
        "tick {} is beyond the window",
        window + 1
    );
    ack(&mut n, 1);
    assert_eq!(ticks(&mut n), vec![window + 1]);
}

#[test]
fn lockstep_stops_at_the_end_tick_and_reports_done() {
    let mut n = node(true, 0, 2);
    ack(&mut n, 2);
    ticks(&mut n);
    n.handle_input(motor(0, 50.0), 0);
    assert_eq!(ticks(&mut n), vec![1]);
    assert_eq!(n.report().state, service_state::RUNNING);
    n.handle_input(motor(1, 50.0), 0);
    assert_eq!(ticks(&mut n), vec![2]);
    n.handle_input(motor(2, 50.0), 0);
    assert!(ticks(&mut n).is_empty());
    assert_eq!(n.report().state, service_state::DONE);
}

#[test]
fn real_time_a_silent_motor_ramps_the_drive_to_a_stop() {
    let p = Profile::default();
    let period = p.run.period_ns();
    let t0 = 1_000_000_000;
    let mut n = node(false, t0, u64::MAX);
    let Wake::At { at_ns } = n.poll_timeout() else {
        panic!("plant-sim has a clock of its own");
    };
    assert_eq!(at_ns, t0 + period - period / 2);
    n.handle_input(motor(0, 1000.0), at_ns);
    n.handle_timeout(at_ns);
    let s = n.poll_output().expect("a state");
    assert_eq!((s.header.tick, s.motor_rpm), (1, 1000.0));
    // no motor state for long past the drive's heartbeat time
    let timeout_periods = u64::from(p.drive.consumer_heartbeat_ms) * 1_000_000 / period + 2;
    let mut last = s.motor_rpm;
    for _ in 0..timeout_periods + 20 {
        let Wake::At { at_ns } = n.poll_timeout() else {
            panic!("a clock");
        };
        n.handle_timeout(at_ns);
        last = n.poll_output().expect("a state").motor_rpm;
    }
    assert!(last < 1000.0, "ramping down: {last}");
    assert!(n.report().deadline_misses > 0);
}
