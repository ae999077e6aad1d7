//! Supervision in real time (issue #4, part): kill -9 a service during a run; the supervisor
//! cleans the dead node, restarts it by policy, the run completes and tracking recovers; no
//! stale shared memory afterwards.

use std::time::Duration;

use polyknee_common::msg::ServiceId;
use polyknee_tests::{HealthWatch, TICKS_PER_S, TestRun, read_csv, signal, wait_for_pid};

/// Real-time runs of this file take turns: six processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

const SIGKILL: i32 = 9;
const SIGCONT: i32 = 18;
const SIGSTOP: i32 = 19;

/// When a disturbance is applied: 3 s into the run, in control periods.
const DISTURB_AT_TICK: u64 = 3 * TICKS_PER_S;

/// Longest wait for the graph to start and reach [`DISTURB_AT_TICK`].
const START_TIMEOUT: Duration = Duration::from_secs(30);

fn kill_and_recover(service: &str) -> String {
    let (s, log) = disturb(service, |pid, _| signal(pid, SIGKILL));
    assert_eq!(s["restarts_by_service"][service], 1, "{service}: {s}");
    eprintln!(
        "kill -9 {service} at ~3 s: restarted once; max error over t >= 7.5 s {:.3} deg",
        s["max_abs_error_deg"]
    );
    log
}

/// Runs 10 s in real time, applies `act` to `service`'s pid once the encoder's heartbeat says
/// the run is 3 s in, checks the run completes, tracking recovers (t >= 7.5 s) and nothing is
/// left behind; returns the summary and the service's log.
fn disturb(service: &str, act: impl FnOnce(u32, &mut HealthWatch)) -> (serde_json::Value, String) {
    let _one_at_a_time = serial();
    let t = TestRun::new(&format!("rs_{}", service.replace('-', "")));
    let work = t.dir.join("work");
    let summary = t.dir.join("summary.json");
    let summary_arg = summary.display().to_string();
    let run = t.spawn_run(
        &work,
        &[
            "--duration",
            "10",
            "--set",
            "run.settle_s=7.5",
            "--summary",
            &summary_arg,
        ],
    );
    let pid = wait_for_pid(&work, service);
    let mut watch = t.health_watch();
    watch.wait_running(
        &ServiceId::ALL,
        ServiceId::Encoder,
        DISTURB_AT_TICK,
        START_TIMEOUT,
    );
    act(pid, &mut watch);
    drop(watch);
    let out = run.wait_with_output().expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{service}: {}\n{err}", out.status);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    let max = s["max_abs_error_deg"].as_f64().expect("max");
    // real-time tracking on a loaded 2-core machine: recovered means back near the lockstep
    // figure (0.17 deg), not the several degrees right after the fault
    assert!(
        max < 1.0,
        "{service}: tracking did not recover: {max} deg\n{s}"
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
    let log = std::fs::read_to_string(work.join(format!("{service}.log"))).unwrap_or_default();
    (s, log)
}

/// Command deadlines the motor misses while the controller is stopped: one per deadline
/// (3 periods, 6 ms) that passed without a command, so 33 ≈ 100 periods = 200 ms at 500 Hz.
const STOPPED_DEADLINES: u64 = 33;

#[test]
fn a_controller_stopped_for_33_command_deadlines_makes_the_motor_hold_then_tracking_recovers() {
    let (s, _) = disturb("controller", |pid, watch| {
        let motor_misses = |hb: &polyknee_tests::Heartbeats| {
            hb.get(ServiceId::Motor).map_or(0, |h| h.deadline_misses)
        };
        let before = motor_misses(watch.update());
        signal(pid, SIGSTOP);
        // the safety bound: the motor holds once the command is 3 periods (6 ms) old; its
        // heartbeat comes every 100 ms; the rest is slack for a loaded 2-core machine
        let held = watch.try_wait(
            "the motor holding (missed command deadlines rising) after SIGSTOP of the controller",
            Duration::from_secs(1),
            |hb| motor_misses(hb) > before,
        );
        let through = held.and_then(|_| {
            watch.try_wait(
                &format!("the motor holding through {STOPPED_DEADLINES} missed command deadlines"),
                Duration::from_secs(10),
                |hb| motor_misses(hb) >= before + STOPPED_DEADLINES,
            )
        });
        // continue the controller before any failure, or it would stay stopped
        signal(pid, SIGCONT);
        if let Err(e) = through {
            panic!("{e}");
        }
    });
    let motor_misses = s["deadline_misses_by_service"]["motor"]
        .as_u64()
        .unwrap_or(0);
    eprintln!(
        "SIGSTOP controller for {STOPPED_DEADLINES} of the motor's command deadlines: motor deadline misses {motor_misses}, restarts {}, max error after {:.3} deg",
        s["restarts_by_service"], s["max_abs_error_deg"]
    );
    assert!(
        motor_misses >= STOPPED_DEADLINES,
        "the summary counts fewer missed deadlines than the motor's heartbeat showed: {s}"
    );
    assert!(
        s["restarts_by_service"].get("controller").is_none(),
        "a stopped process is not dead: {s}"
    );
}

#[test]
fn killed_encoder_is_restarted_and_tracking_recovers() {
    kill_and_recover("encoder");
}

#[test]
fn killed_planner_is_restarted_and_tracking_recovers() {
    kill_and_recover("planner");
}

#[test]
fn killed_controller_is_restarted_and_tracking_recovers() {
    kill_and_recover("controller");
}

#[test]
fn killed_motor_is_restarted_and_tracking_recovers() {
    kill_and_recover("motor");
}

#[test]
fn killed_plant_sim_is_restarted_and_tracking_recovers() {
    let log = kill_and_recover("plant-sim");
    // the new instance resumed the leg where the dead one left it (the world does not reset)
    assert!(
        log.contains("resuming the leg at rod length"),
        "plant-sim did not resume the leg:\n{log}"
    );
}

#[test]
fn with_manual_arming_the_motor_holds_until_polyknee_arm() {
    let _one_at_a_time = serial();
    let t = TestRun::new("arm");
    let work = t.dir.join("work");
    let csv = t.dir.join("run.csv");
    let csv_arg = csv.display().to_string();
    let run = t.spawn_run(
        &work,
        &[
            "--duration",
            "6",
            "--set",
            "run.arming=manual",
            "--csv",
            &csv_arg,
        ],
    );
    wait_for_pid(&work, "controller");
    // arm once the run is past the unarmed stretch checked below (t < 1 s), with a margin
    let mut watch = t.health_watch();
    let hb = watch.wait_running(
        &ServiceId::ALL,
        ServiceId::Encoder,
        TICKS_PER_S * 3 / 2,
        START_TIMEOUT,
    );
    drop(watch);
    let arm = t.polyknee().arg("arm").output().expect("polyknee arm");
    assert!(arm.status.success(), "{}", polyknee_tests::text(&arm));
    let armed_at = hb
        .get(ServiceId::Encoder)
        .map_or(0.0, |h| h.header.tick as f64 / TICKS_PER_S as f64);
    let out = run.wait_with_output().expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = read_csv(&csv);
    let (t_col, knee_col, rpm_col) = (0, 3, 8);
    let k0 = rows[0][knee_col];
    for r in rows.iter().filter(|r| r[t_col] < 1.0) {
        assert!(r[rpm_col].abs() < 1.0, "motor moved before arming: {r:?}");
        assert!(
            (r[knee_col] - k0).abs() < 0.3,
            "leg moved before arming: {r:?}"
        );
    }
    let moved = rows
        .iter()
        .filter(|r| r[t_col] > 5.0)
        .any(|r| r[rpm_col].abs() > 100.0);
    eprintln!(
        "armed by `polyknee arm` at t ≥ {armed_at:.1} s; the motor followed after it: {moved}"
    );
    assert!(moved, "the motor never moved after `polyknee arm`");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
