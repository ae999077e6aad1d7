//! Fault injection in lockstep (issue #4, the parts that exist): NaN commands, a frozen encoder,
//! a spike, and a reference beyond the range of motion. Each must end in a hold (or a rejected
//! sample), be counted, and never move the leg uncontrolled.

use polyknee_tests::{TestRun, read_csv, text};

struct Run {
    summary: serde_json::Value,
    rows: Vec<Vec<f64>>,
}

const T: usize = 0;
const TRUE_KNEE: usize = 3;
const MOTOR_RPM: usize = 8;

fn run(tag: &str, extra: &[&str]) -> Run {
    let t = TestRun::new(tag);
    let csv = t.dir.join("run.csv");
    let mut args = vec!["--lockstep", "--duration", "12", "--csv"];
    let csv_s = csv.display().to_string();
    args.push(&csv_s);
    args.extend_from_slice(extra);
    let (out, summary) = t.run(&args);
    assert!(out.status.success(), "{}", text(&out));
    let rows = read_csv(&csv);
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
    Run {
        summary: summary.expect("summary"),
        rows,
    }
}

fn at(r: &Run, t_s: f64) -> &Vec<f64> {
    r.rows
        .iter()
        .find(|row| row[T] >= t_s - 1e-9)
        .expect("row at time")
}

fn faults(r: &Run, svc: &str) -> u64 {
    r.summary["faults_by_service"][svc].as_u64().unwrap_or(0)
}

#[test]
fn injected_nan_commands_are_rejected_and_the_leg_holds() {
    let r = run("nan", &["--inject", "controller:nan@5"]);
    assert!(
        r.summary["rejected_commands"].as_u64().unwrap_or(0) > 1000,
        "{}",
        r.summary
    );
    assert!(faults(&r, "motor") > 1000, "{}", r.summary);
    let k0 = at(&r, 5.0)[TRUE_KNEE];
    for row in r.rows.iter().filter(|row| row[T] > 5.0) {
        assert!(
            (row[TRUE_KNEE] - k0).abs() < 1.0,
            "leg moved: {row:?} (knee at 5 s {k0})"
        );
        if row[T] > 5.3 {
            assert!(row[MOTOR_RPM].abs() < 1.0, "motor not holding: {row:?}");
        }
    }
}

#[test]
fn a_frozen_encoder_is_detected_and_the_controller_holds() {
    let r = run("frz", &["--inject", "encoder:freeze@3"]);
    assert!(faults(&r, "controller") >= 1, "{}", r.summary);
    assert!(
        r.summary["frozen_encoder_periods"].as_u64().unwrap_or(0) > 1000,
        "{}",
        r.summary
    );
    let k0 = at(&r, 3.0)[TRUE_KNEE];
    let worst = r
        .rows
        .iter()
        .filter(|row| row[T] > 3.0)
        .map(|row| (row[TRUE_KNEE] - k0).abs())
        .fold(0.0, f64::max);
    eprintln!("frozen encoder: the leg moved at most {worst:.2} deg after the freeze");
    assert!(worst < 4.0, "the leg moved {worst} deg on a frozen encoder");
    assert!(at(&r, 11.0)[MOTOR_RPM].abs() < 1.0, "motor not stopped");
}

#[test]
fn an_encoder_spike_is_rejected_and_tracking_goes_on() {
    let r = run("spk", &["--inject", "encoder:spike@4"]);
    assert_eq!(faults(&r, "encoder"), 1, "{}", r.summary);
    let max = r.summary["max_abs_error_deg"].as_f64().expect("max");
    assert!(max <= 0.2, "tracking after the spike: {max} deg");
}

#[test]
fn a_reference_beyond_the_range_of_motion_is_clamped_and_the_leg_stays_inside() {
    let r = run(
        "rom",
        &[
            "--set",
            "planner.max_knee_deg=90",
            "--set",
            "planner.min_knee_deg=0",
        ],
    );
    assert!(
        r.summary["reference_clamped_periods"].as_u64().unwrap_or(0) > 100,
        "{}",
        r.summary
    );
    let max = r.summary["max_true_knee_deg"].as_f64().expect("max knee");
    let min = r
        .rows
        .iter()
        .map(|row| row[TRUE_KNEE])
        .fold(f64::INFINITY, f64::min);
    eprintln!("reference 0..90 deg: the leg stayed in {min:.2}..{max:.2} deg (soft limits 2..88)");
    assert!(
        max <= 88.0 && min >= 2.0,
        "left the soft limits: {min}..{max}"
    );
}
