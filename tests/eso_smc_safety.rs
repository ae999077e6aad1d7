//! The safety chain with `controller.kind = "eso-smc"` (issue 14 item 2), on either feedback
//! (`controller.feedback = "encoder"` and `"fused"`, issue 23): the cases of `faults.rs`,
//! `inject_batch.rs` and `restart.rs` with the new law. An injected NaN
//! command is rejected and the leg holds; a frozen encoder is detected and held; a spike is
//! rejected and tracking goes on; batch injects as lockstep does; a killed controller is
//! restarted and tracking recovers. Each test has its own iceoryx2 domain (`TestRun`) and waits
//! on events (the run's end, the encoder's heartbeat), never on a sleep.

use std::time::Duration;

use polyknee_common::msg::ServiceId;
use polyknee_tests::{TICKS_PER_S, TestRun, read_csv, signal, text, wait_for_pid};

const KIND: &str = "controller.kind=\"eso-smc\"";
/// Every feedback the law runs on, each with the knee travel a frozen encoder may cost to the
/// end of the run (detection, the stop, the hold), deg: fused, caught from the motor's encoder
/// within 0.5° and stopped within 1.7° (services/supervisor/tests/freeze.rs, issue 23); the
/// encoder alone, the command-predicted 3 mm of rod (docs/SAFETY.md).
const FEEDBACKS: [(&str, f64); 2] = [("encoder", 4.0), ("fused", 2.0)];

/// The `--set` of `feedback`.
fn feedback_set(feedback: &str) -> String {
    format!("controller.feedback=\"{feedback}\"")
}
const T: usize = 0;
const TRUE_KNEE: usize = 3;
const MOTOR_RPM: usize = 8;

/// A 12 s lockstep run with eso-smc on `feedback` and `extra`; the summary and the CSV rows.
fn lockstep(tag: &str, feedback: &str, extra: &[&str]) -> (serde_json::Value, Vec<Vec<f64>>) {
    let t = TestRun::new(&format!("{tag}{}", &feedback[..1]));
    let csv = t.dir.join("run.csv");
    let csv_s = csv.display().to_string();
    let fb = feedback_set(feedback);
    let mut args = vec![
        "--lockstep",
        "--duration",
        "12",
        "--csv",
        &csv_s,
        "--set",
        KIND,
        "--set",
        &fb,
    ];
    args.extend_from_slice(extra);
    let (out, summary) = t.run(&args);
    assert!(out.status.success(), "{}", text(&out));
    let summary = summary.expect("summary");
    assert_eq!(summary["controller"], "eso-smc", "{summary}");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
    (summary, read_csv(&csv))
}

fn at(rows: &[Vec<f64>], t_s: f64) -> &Vec<f64> {
    rows.iter()
        .find(|row| row[T] >= t_s - 1e-9)
        .expect("row at time")
}

#[test]
fn eso_smc_tracks_and_its_nan_commands_are_rejected_and_held() {
    for (feedback, _) in FEEDBACKS {
        nan_commands_are_rejected_and_held(feedback);
    }
}

fn nan_commands_are_rejected_and_held(feedback: &str) {
    let (s, rows) = lockstep("esonan", feedback, &["--inject", "controller:nan@5"]);
    assert!(s["rejected_commands"].as_u64().unwrap_or(0) > 1000, "{s}");
    assert!(
        s["faults_by_service"]["motor"].as_u64().unwrap_or(0) > 1000,
        "{s}"
    );
    // before the fault it tracked: 10 deg of the sine in the first 5 s at well under 1 deg
    let before = rows
        .iter()
        .filter(|r| r[T] > 1.0 && r[T] < 5.0)
        .map(|r| (r[1] - r[TRUE_KNEE]).abs())
        .fold(0.0, f64::max);
    assert!(
        before < 0.5,
        "eso-smc ({feedback}) before the fault: {before} deg"
    );
    let k0 = at(&rows, 5.0)[TRUE_KNEE];
    for row in rows.iter().filter(|row| row[T] > 5.0) {
        assert!((row[TRUE_KNEE] - k0).abs() < 1.0, "leg moved: {row:?}");
        if row[T] > 5.3 {
            assert!(row[MOTOR_RPM].abs() < 1.0, "motor not holding: {row:?}");
        }
    }
}

#[test]
fn eso_smc_holds_on_a_frozen_encoder() {
    for (feedback, bound_deg) in FEEDBACKS {
        holds_on_a_frozen_encoder(feedback, bound_deg);
    }
}

fn holds_on_a_frozen_encoder(feedback: &str, bound_deg: f64) {
    let (s, rows) = lockstep("esofrz", feedback, &["--inject", "encoder:freeze@3"]);
    assert!(
        s["faults_by_service"]["controller"].as_u64().unwrap_or(0) >= 1,
        "{s}"
    );
    assert!(
        s["frozen_encoder_periods"].as_u64().unwrap_or(0) > 1000,
        "{s}"
    );
    let k0 = at(&rows, 3.0)[TRUE_KNEE];
    let worst = rows
        .iter()
        .filter(|row| row[T] > 3.0)
        .map(|row| (row[TRUE_KNEE] - k0).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < bound_deg,
        "{feedback}: the leg moved {worst} deg on a frozen encoder (bound {bound_deg})"
    );
    assert!(at(&rows, 11.0)[MOTOR_RPM].abs() < 1.0, "motor not stopped");
}

#[test]
fn eso_smc_rejects_a_spike_and_goes_on_tracking() {
    for (feedback, _) in FEEDBACKS {
        let (s, _) = lockstep("esospk", feedback, &["--inject", "encoder:spike@4"]);
        assert_eq!(s["faults_by_service"]["encoder"], 1, "{s}");
        let max = s["max_abs_error_deg"].as_f64().expect("max");
        assert!(
            max <= 0.2,
            "{feedback}: tracking after the spike: {max} deg"
        );
    }
}

#[test]
fn eso_smc_batch_injects_as_lockstep_does() {
    for (feedback, _) in FEEDBACKS {
        batch_injects_as_lockstep_does(feedback);
    }
}

fn batch_injects_as_lockstep_does(feedback: &str) {
    let t = TestRun::new(&format!("esoinj{}", &feedback[..1]));
    let csv = |name: &str| t.dir.join(name);
    let b = csv("batch.csv");
    let fb = feedback_set(feedback);
    let out = t
        .polyknee()
        .args([
            "batch",
            "--quiet",
            "--duration",
            "8",
            "--set",
            KIND,
            "--set",
            &fb,
        ])
        .args(["--inject", "controller:nan@5", "--csv"])
        .arg(&b)
        .output()
        .expect("polyknee batch");
    assert!(out.status.success(), "{}", text(&out));
    let l = csv("lockstep.csv");
    let l_s = l.display().to_string();
    let (out, _) = t.run(&[
        "--lockstep",
        "--no-record",
        "--duration",
        "8",
        "--set",
        KIND,
        "--set",
        &fb,
        "--inject",
        "controller:nan@5",
        "--csv",
        &l_s,
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let (b, l) = (
        std::fs::read_to_string(&b).expect("batch csv"),
        std::fs::read_to_string(&l).expect("lockstep csv"),
    );
    assert_eq!(b.lines().count(), 4002, "rows of the batch run");
    if let Some((i, (x, y))) = b
        .lines()
        .zip(l.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
    {
        panic!(
            "{feedback}: batch and lockstep differ first at row {i}:\nbatch    {x}\nlockstep {y}"
        );
    }
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn a_killed_eso_smc_controller_is_restarted_and_tracking_recovers() {
    for (feedback, _) in FEEDBACKS {
        killed_controller_is_restarted(feedback);
    }
}

fn killed_controller_is_restarted(feedback: &str) {
    const SIGKILL: i32 = 9;
    let t = TestRun::new(&format!("esors{}", &feedback[..1]));
    let fb = feedback_set(feedback);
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
            "--set",
            KIND,
            "--set",
            &fb,
            "--summary",
            &summary_arg,
        ],
    );
    let pid = wait_for_pid(&work, "controller");
    let mut watch = t.health_watch();
    watch.wait_running(
        &ServiceId::ALL,
        ServiceId::Encoder,
        3 * TICKS_PER_S,
        Duration::from_secs(30),
    );
    signal(pid, SIGKILL);
    drop(watch);
    let out = run.wait_with_output().expect("run");
    assert!(
        out.status.success(),
        "{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    assert_eq!(s["controller"], "eso-smc", "{s}");
    assert_eq!(s["restarts_by_service"]["controller"], 1, "{s}");
    let max = s["max_abs_error_deg"].as_f64().expect("max");
    assert!(
        max < 1.0,
        "{feedback}: tracking did not recover: {max} deg\n{s}"
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
