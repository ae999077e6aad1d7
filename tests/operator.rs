//! The operator's acknowledged commands (issue #22): `polyknee arm`, `disarm` and `stop` print
//! the supervisor's answer, a refusal exits 1, and with no supervisor on the domain the command
//! fails at once naming the domain and how to list running ones.

use std::time::{Duration, Instant};

use polyknee_common::msg::ServiceId;
use polyknee_tests::{HealthWatch, TestRun, signal, text, wait_exit, wait_for_pid};

const SIGKILL: i32 = 9;

/// Longest wait for the graph to start.
const START_TIMEOUT: Duration = Duration::from_secs(30);

#[test]
fn with_no_supervisor_arm_fails_at_once_naming_the_domain() {
    let t = TestRun::new("nobody");
    let t0 = Instant::now();
    let out = t
        .polyknee()
        .args(["arm", "--domain", "nobody-here"])
        .output()
        .expect("polyknee arm");
    let took = t0.elapsed();
    eprintln!(
        "polyknee arm --domain nobody-here: {:?} after {took:?}",
        out.status
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("domain `nobody-here` has no `polyknee run`")
            && err.contains("polyknee domains"),
        "{err}"
    );
    // the bound (a command that hopes would wait on topics nobody reads)
    assert!(took < Duration::from_secs(3), "took {took:?}");
    assert!(
        !polyknee_runtime::ipc::known_domains().contains(&"nobody-here".to_string()),
        "asking created the domain"
    );
}

fn ask(t: &TestRun, args: &[&str]) -> (Option<i32>, String, String) {
    let out = t.polyknee().args(args).output().expect("polyknee");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_manual_graph_confirms_arm_and_disarm_refuses_an_arm_while_the_motor_is_down_and_confirms_the_stop()
 {
    let t = TestRun::new("operator");
    let work = t.dir.join("work");
    // a restart back-off longer than the test: the killed motor stays down until the stop
    let mut run = t.spawn_run(
        &work,
        &[
            "--forever",
            "--no-record",
            "--set",
            "run.arming=manual",
            "--set",
            "supervisor.backoff_ms=60000",
        ],
    );
    // the graph's own processes first: a watcher already in the domain would make it busy
    wait_for_pid(&work, "controller");
    let mut watch: HealthWatch = t.health_watch();
    let graph = [
        ServiceId::PlantSim,
        ServiceId::Motor,
        ServiceId::Encoder,
        ServiceId::Planner,
        ServiceId::Controller,
    ];
    watch.wait_running(&graph, ServiceId::Encoder, 1, START_TIMEOUT);
    drop(watch);

    let (code, said, err) = ask(&t, &["arm"]);
    assert_eq!(code, Some(0), "{said}{err}");
    assert!(
        said.contains(&format!("domain `{}`: armed", t.domain)),
        "{said}"
    );
    let (code, said, err) = ask(&t, &["disarm"]);
    assert_eq!(code, Some(0), "{said}{err}");
    assert!(said.contains("disarmed: the motor holds"), "{said}");

    let motor = wait_for_pid(&work, "motor");
    signal(motor, SIGKILL);
    // each ask waits on the supervisor's answer; an arm answered before the supervisor saw the
    // death is withdrawn by it, so only a refusal ends this
    let mut refusal = None;
    let mut answers = Vec::new();
    for _ in 0..200 {
        let (code, said, err) = ask(&t, &["arm"]);
        if code == Some(1) {
            refusal = Some(err);
            break;
        }
        answers.push(format!("{code:?} {said}{err}"));
    }
    let refusal = refusal.unwrap_or_else(|| panic!("no refusal after the kill: {answers:?}"));
    assert!(
        refusal.contains("arm refused: motor is down (restarting)"),
        "{refusal}"
    );
    eprintln!(
        "after kill -9 motor: {} arm(s) answered before the refusal: {refusal}",
        answers.len()
    );

    let (code, said, err) = ask(&t, &["stop"]);
    assert_eq!(code, Some(0), "{said}{err}");
    assert!(said.contains("stop requested: stop accepted"), "{said}");
    assert!(said.contains("the run has ended: stopped after"), "{said}");
    eprintln!("{said}");
    let status = wait_exit(
        &mut run,
        "polyknee run after polyknee stop",
        Duration::from_secs(10),
    )
    .unwrap_or_else(|e| panic!("{e:?}"));
    eprintln!("polyknee run: {status}");
    let (code, _, err) = ask(&t, &["arm"]);
    assert_eq!(code, Some(2), "after the run: no supervisor answers: {err}");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
