//! Stopping a real-time run from outside: Ctrl-C (SIGINT) to `polyknee run` stops every service
//! in order, writes the summary and leaves nothing behind; a supervisor killed with SIGKILL takes
//! its services with it (each gets SIGTERM from the kernel and stops as on Ctrl-C, the motor
//! service with a hold) — no orphans run on unsupervised.

use std::path::Path;
use std::time::{Duration, Instant};

use polyknee_common::msg::ServiceId;
use polyknee_tests::{TICKS_PER_S, TestRun, signal, try_wait_until, wait_exit, wait_for_pid};

const SIGINT: i32 = 2;
const SIGKILL: i32 = 9;

/// The services of the default graph, by the names of their pid files.
const SERVICES: [&str; 6] = [
    "recorder",
    "plant-sim",
    "motor",
    "encoder",
    "planner",
    "controller",
];

/// Real-time runs of this file take turns: seven processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// Whether `pid` is a live process (not a zombie): `/proc/PID/stat` exists with a state ≠ Z.
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            // "pid (comm) S ..." — the state follows the last ')'
            s.rsplit_once(')')
                .and_then(|(_, rest)| rest.split_whitespace().next().map(|st| st != "Z"))
        })
        .unwrap_or(false)
}

/// The pids of every service of the run in `work`, once all are started.
fn service_pids(work: &Path) -> Vec<(&'static str, u32)> {
    SERVICES
        .iter()
        .map(|s| (*s, wait_for_pid(work, s)))
        .collect()
}

/// Waits up to `limit` for all of `pids` to exit; returns those still alive.
fn wait_all_gone(pids: &[(&'static str, u32)], limit: Duration) -> Vec<(&'static str, u32)> {
    let left = || -> Vec<_> { pids.iter().copied().filter(|(_, p)| alive(*p)).collect() };
    match try_wait_until("every service to exit", limit, polyknee_tests::POLL, || {
        let l = left();
        if l.is_empty() {
            Ok(())
        } else {
            Err(format!("{l:?}"))
        }
    }) {
        Ok(()) => Vec::new(),
        Err(_) => left(),
    }
}

/// Waits until every service of the run in `t`'s domain runs and the run is 2 s in (its
/// encoder's heartbeat tick): a stop from then on interrupts a running graph.
fn wait_until_running(t: &TestRun) {
    let mut watch = t.health_watch();
    watch.wait_running(
        &ServiceId::ALL,
        ServiceId::Encoder,
        2 * TICKS_PER_S,
        Duration::from_secs(30),
    );
}

#[test]
fn ctrl_c_stops_every_service_writes_the_summary_and_leaves_nothing() {
    let _one_at_a_time = serial();
    let t = TestRun::new("stop_int");
    let work = t.dir.join("work");
    let summary = t.dir.join("summary.json");
    let summary_arg = summary.display().to_string();
    let mut run = t.spawn_run(&work, &["--duration", "30", "--summary", &summary_arg]);
    let pids = service_pids(&work);
    wait_until_running(&t);
    let t_int = Instant::now();
    signal(run.id(), SIGINT);
    let status = wait_exit(
        &mut run,
        "polyknee run after SIGINT",
        Duration::from_secs(15),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let stopped_in = t_int.elapsed();
    let err = run
        .stderr
        .take()
        .map(|mut e| {
            let mut s = String::new();
            let _ = std::io::Read::read_to_string(&mut e, &mut s);
            s
        })
        .unwrap_or_default();
    eprintln!("SIGINT → polyknee run exited ({status}) after {stopped_in:?}");
    let left = wait_all_gone(&pids, Duration::from_secs(1));
    assert!(
        left.is_empty(),
        "services still running after the stop: {left:?}\n{err}"
    );
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&summary).unwrap_or_else(|e| panic!("no summary: {e}\n{err}")),
    )
    .expect("summary json");
    let samples = s["samples"].as_u64().expect("samples");
    // 2 s at 500 Hz or a little more were run before the interrupt (30 s were asked for)
    assert!(
        (200..5000).contains(&samples),
        "{samples} samples before the interrupt\n{s}"
    );
    assert_eq!(s["shutdown_hold_confirmed"], true, "{s}");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn a_killed_supervisor_takes_its_services_down_with_a_hold() {
    let _one_at_a_time = serial();
    let t = TestRun::new("stop_kill");
    let work = t.dir.join("work");
    let mut run = t.spawn_run(&work, &["--duration", "30"]);
    let pids = service_pids(&work);
    wait_until_running(&t);
    signal(run.id(), SIGKILL);
    let _ = run.wait();
    let left = wait_all_gone(&pids, Duration::from_secs(5));
    assert!(
        left.is_empty(),
        "services still running 5 s after the supervisor was killed: {left:?}"
    );
    // every service stopped the way Ctrl-C stops it (the motor service: hold, then exit)
    for (name, _) in &pids {
        let log = std::fs::read_to_string(work.join(format!("{name}.log"))).unwrap_or_default();
        assert!(
            log.contains("stopped by SIGTERM"),
            "{name} did not stop by the supervisor's death signal:\n{log}"
        );
    }
    // the supervisor's own node is left to `polyknee clean`, which removes all of it
    let out = t
        .polyknee()
        .args(["clean"])
        .output()
        .expect("polyknee clean");
    assert!(out.status.success(), "{}", polyknee_tests::text(&out));
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
