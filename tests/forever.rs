//! Runs until stopped (issue 11): `polyknee run --forever` lasts until SIGTERM, SIGINT or
//! `polyknee stop --domain D`, then stops in the usual order — the motor's last state a hold
//! (or a disabled drive), every service gone, the summary written — in real time and in
//! lockstep. Its logs carry no colour codes and no progress line when stderr is not a terminal.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use polyknee_common::msg::{MotorState, drive_state};
use polyknee_common::topics;
use polyknee_runtime::ipc::{Domain, Sub};
use polyknee_tests::{TICKS_PER_S, TestRun, signal, text, try_wait_until, wait_for_pid};

const SIGTERM: i32 = 15;

/// Real-time runs of this file take turns: seven processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// `polyknee run --forever --no-record --summary FILE ARGS…` in `t`'s domain, logging at info
/// (so that the services' log files have lines to look at); stdout and stderr piped, neither
/// a terminal.
fn spawn_forever(t: &TestRun, work: &Path, summary: &Path, args: &[&str]) -> Child {
    t.polyknee()
        .env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .args(["run", "--forever", "--no-record", "--work-dir"])
        .arg(work)
        .arg("--summary")
        .arg(summary)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("polyknee run --forever")
}

/// The motor's states as the test sees them on `polyknee/motor/state`.
struct MotorWatch {
    states: Sub<MotorState>,
    last: Option<MotorState>,
    // dropped after the subscriber: the node it belongs to
    _node: Box<dyn std::any::Any>,
}

impl MotorWatch {
    /// Opens the watch once the run in `work` has started every service (the supervisor
    /// refuses a domain that already has live nodes, so not before).
    fn open(t: &TestRun, work: &Path) -> Self {
        for s in ["plant-sim", "motor", "encoder", "planner", "controller"] {
            wait_for_pid(work, s);
        }
        let domain = Domain::new(&t.domain).expect("domain");
        let node = domain.node("polyknee-test-motor").expect("test node");
        let states = domain
            .subscriber(&node, &topics::MOTOR_STATE, 256)
            .expect("subscribe to polyknee/motor/state");
        Self {
            states,
            last: None,
            _node: Box::new(node),
        }
    }

    fn update(&mut self) {
        let last = &mut self.last;
        // the run removes the domain's files at its end: what was taken before counts
        let _ = self.states.drain(|m| *last = Some(m));
    }

    /// Waits until the run has run `seconds` of its time (the motor's tick) with the graph
    /// armed (the motor following commands).
    fn wait_running(&mut self, seconds: u64) {
        let tick = seconds * TICKS_PER_S;
        try_wait_until(
            &format!("the motor running at tick {tick}"),
            Duration::from_secs(40),
            polyknee_tests::POLL,
            || {
                self.update();
                match self.last {
                    Some(m) if m.header.tick >= tick && m.drive_state == drive_state::RUNNING => {
                        Ok(())
                    }
                    other => Err(format!("{other:?}")),
                }
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
    }

    /// Takes states until `run` has exited (up to 20 s); returns its exit status.
    fn until_exit(&mut self, run: &mut Child, what: &str) -> std::process::ExitStatus {
        let status = try_wait_until(
            &format!("{what} to exit"),
            Duration::from_secs(20),
            polyknee_tests::POLL,
            || {
                self.update();
                match run.try_wait() {
                    Ok(Some(status)) => Ok(status),
                    Ok(None) => Err("still running".into()),
                    Err(e) => Err(format!("wait failed: {e}")),
                }
            },
        );
        status.unwrap_or_else(|e| {
            let _ = run.kill();
            let _ = run.wait();
            panic!("{e}")
        })
    }
}

/// stdout and stderr of a finished child.
fn outputs(run: &mut Child) -> (String, String) {
    let read = |r: Option<&mut dyn std::io::Read>| {
        let mut s = String::new();
        if let Some(r) = r {
            let _ = r.read_to_string(&mut s);
        }
        s
    };
    let out = read(run.stdout.as_mut().map(|r| r as &mut dyn std::io::Read));
    let err = read(run.stderr.as_mut().map(|r| r as &mut dyn std::io::Read));
    (out, err)
}

/// What every stop of a run until stopped must leave: exit 0, the motor's last state a hold
/// (seen by the test on the topic, and by the supervisor), the summary written, no colour
/// codes or progress updates anywhere, nothing left in the domain.
fn check_stopped(
    t: &TestRun,
    work: &Path,
    summary: &Path,
    status: std::process::ExitStatus,
    motor: &MotorWatch,
    (out, err): (String, String),
) -> serde_json::Value {
    let all = format!("status {status}\n--- stdout\n{out}\n--- stderr\n{err}");
    assert!(status.success(), "{all}");
    let last = motor.last.expect("motor states seen");
    assert!(
        matches!(
            last.drive_state,
            drive_state::HOLDING | drive_state::DISABLED
        ),
        "the motor's last state is not a hold: {last:?}\n{all}"
    );
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(summary).unwrap_or_else(|e| panic!("no summary: {e}\n{all}")),
    )
    .expect("summary json");
    assert_eq!(s["shutdown_hold_confirmed"], true, "{s}\n{all}");
    assert!(
        s["samples"].as_u64().is_some_and(|n| n >= TICKS_PER_S),
        "{s}"
    );
    assert!(
        err.contains("actuator commanded to hold: last motor state"),
        "{all}"
    );
    assert!(out.contains("actuator left in hold"), "{all}");
    // the journal's view: no ANSI colour codes, no `\r` progress updates
    for (name, log) in [("stdout", &out), ("stderr", &err)] {
        assert!(!log.contains('\u{1b}'), "colour codes in {name}:\n{log}");
        assert!(!log.contains('\r'), "a progress line in {name}:\n{log}");
    }
    let mut lines = 0;
    for s in ["plant-sim", "motor", "encoder", "planner", "controller"] {
        let log = std::fs::read_to_string(work.join(format!("{s}.log"))).unwrap_or_default();
        assert!(!log.contains('\u{1b}'), "colour codes in {s}.log:\n{log}");
        lines += log.lines().count();
    }
    assert!(lines > 0, "the services logged nothing at RUST_LOG=info");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
    s
}

#[test]
fn a_forever_run_stops_on_sigterm_with_the_actuator_in_hold_and_the_summary_written() {
    let _one_at_a_time = serial();
    let t = TestRun::new("forever_term");
    let (work, summary) = (t.dir.join("work"), t.dir.join("summary.json"));
    let mut run = spawn_forever(&t, &work, &summary, &[]);
    let mut motor = MotorWatch::open(&t, &work);
    motor.wait_running(2);
    signal(run.id(), SIGTERM);
    let status = motor.until_exit(&mut run, "polyknee run after SIGTERM");
    let io = outputs(&mut run);
    assert!(io.1.contains("interrupted"), "{}", io.1);
    let s = check_stopped(&t, &work, &summary, status, &motor, io);
    assert_eq!(s["mode"], "real-time", "{s}");
}

#[test]
fn polyknee_stop_ends_a_forever_run_in_real_time_and_in_lockstep() {
    let _one_at_a_time = serial();
    for lockstep in [false, true] {
        let t = TestRun::new(if lockstep {
            "stop_cmd_ls"
        } else {
            "stop_cmd_rt"
        });
        let (work, summary) = (t.dir.join("work"), t.dir.join("summary.json"));
        let args: &[&str] = if lockstep { &["--lockstep"] } else { &[] };
        let mut run = spawn_forever(&t, &work, &summary, args);
        let mut motor = MotorWatch::open(&t, &work);
        motor.wait_running(2);
        let stop = t
            .polyknee()
            .args(["stop", "--domain", &t.domain])
            .output()
            .expect("polyknee stop");
        let status = motor.until_exit(&mut run, "polyknee run after polyknee stop");
        let io = outputs(&mut run);
        assert!(stop.status.success(), "{}\n{}", text(&stop), io.1);
        let said = String::from_utf8_lossy(&stop.stdout);
        assert!(
            said.contains("stop requested") && said.contains("the run has ended"),
            "{said}"
        );
        assert!(
            io.1.contains("stop requested by `polyknee stop` (pid"),
            "{}",
            io.1
        );
        let s = check_stopped(&t, &work, &summary, status, &motor, io);
        let mode = if lockstep { "lockstep" } else { "real-time" };
        assert_eq!(s["mode"], mode, "{s}");
    }
}

#[test]
fn polyknee_stop_without_a_run_and_forever_where_it_does_not_fit_name_the_fix() {
    let t = TestRun::new("forever_cli");
    let stop = t
        .polyknee()
        .args(["stop", "--domain", &t.domain])
        .output()
        .expect("polyknee stop");
    assert_eq!(stop.status.code(), Some(2), "{}", text(&stop));
    assert!(
        String::from_utf8_lossy(&stop.stderr).contains("has no `polyknee run`"),
        "{}",
        text(&stop)
    );
    let cases: [(&[&str], &str); 4] = [
        (
            &["run", "--set", "run.duration_s=always"],
            "--set run.duration_s=always: `run.duration_s` = \"always\" is not allowed; expected a number of seconds (0.01..=86400), or \"forever\" to run until stopped",
        ),
        (
            &["run", "--forever", "--duration", "5"],
            "cannot be used with",
        ),
        (
            &["batch", "--forever"],
            "`polyknee batch` runs a bounded time",
        ),
        (
            &["batch", "--set", "run.duration_s=forever"],
            "`polyknee batch` runs a bounded time",
        ),
    ];
    for (args, expect) in cases {
        let out = Command::new(polyknee_tests::bin_dir().join("polyknee"))
            .env("POLYKNEE_DOMAIN", &t.domain)
            .args(args)
            .output()
            .expect("polyknee");
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(expect),
            "{args:?}: expected `{expect}` in\n{err}"
        );
    }
    assert!(t.leftovers().is_empty(), "{:?}", t.leftovers());
}
