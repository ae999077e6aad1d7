//! Supervision in real time (issue #4, part): kill -9 a service during a run; the supervisor
//! cleans the dead node, restarts it by policy, the run completes and tracking recovers; no
//! stale shared memory afterwards.

use std::time::{Duration, Instant};

use polyknee_tests::{TestRun, read_csv, signal, wait_for_pid};

/// Real-time runs of this file take turns: six processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

const SIGKILL: i32 = 9;
const SIGCONT: i32 = 18;
const SIGSTOP: i32 = 19;

fn kill_and_recover(service: &str) -> String {
    let (s, log) = disturb(service, |pid| signal(pid, SIGKILL));
    assert_eq!(s["restarts_by_service"][service], 1, "{service}: {s}");
    eprintln!(
        "kill -9 {service} at ~3 s: restarted once; max error over t >= 7.5 s {:.3} deg",
        s["max_abs_error_deg"]
    );
    log
}

/// Runs 10 s in real time, applies `act` to `service`'s pid 3 s in, checks the run completes,
/// tracking recovers (t >= 7.5 s) and nothing is left behind; returns the summary and the
/// service's log.
fn disturb(service: &str, act: impl FnOnce(u32)) -> (serde_json::Value, String) {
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
    // wait until the run is 3 s in (the pid files exist from the start), then kill -9
    let pid = wait_for_pid(&work, service);
    std::thread::sleep(Duration::from_secs(3));
    act(pid);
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

#[test]
fn a_controller_stopped_for_200_ms_makes_the_motor_hold_then_tracking_recovers() {
    let (s, _) = disturb("controller", |pid| {
        signal(pid, SIGSTOP);
        std::thread::sleep(Duration::from_millis(200));
        signal(pid, SIGCONT);
    });
    let motor_misses = s["deadline_misses_by_service"]["motor"]
        .as_u64()
        .unwrap_or(0);
    eprintln!(
        "SIGSTOP controller 200 ms: motor stale periods {motor_misses}, restarts {}, max error after {:.3} deg",
        s["restarts_by_service"], s["max_abs_error_deg"]
    );
    // 200 ms at 500 Hz is 100 periods; the motor holds once the command is 3 periods old
    assert!(motor_misses >= 50, "the motor did not hold: {s}");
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
    let t0 = Instant::now();
    while !work.join("controller.pid").exists() && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_secs(2));
    let arm = t.polyknee().arg("arm").output().expect("polyknee arm");
    assert!(arm.status.success(), "{}", polyknee_tests::text(&arm));
    let armed_at = t0.elapsed().as_secs_f64();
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
        "armed by `polyknee arm` about {armed_at:.1} s after start; the motor followed after it: {moved}"
    );
    assert!(moved, "the motor never moved after `polyknee arm`");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
