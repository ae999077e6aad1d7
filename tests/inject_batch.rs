//! `polyknee batch --inject X` injects exactly as `polyknee run --lockstep --inject X` does
//! (issue #10, item 2): for every injection kind the two give identical CSV rows, and batch
//! without the injection differs from batch with it. A malformed `--inject` is refused with a
//! message that names the argument and the fix. The same holds on the sim-wire profile (the
//! EPOS4 and AMT203-V drivers against the simulated devices), with and without each fault.

use std::path::Path;

use polyknee_tests::{TestRun, text, wire_sets};

/// Short runs: the fault at 5 s, 3 s of its consequences.
const DURATION: &str = "8";

/// `polyknee batch --quiet --duration 8 --csv CSV ARGS…`; the CSV text.
fn batch(t: &TestRun, csv: &Path, args: &[&str]) -> String {
    let out = t
        .polyknee()
        .args(["batch", "--quiet", "--duration", DURATION, "--csv"])
        .arg(csv)
        .args(args)
        .output()
        .expect("polyknee batch");
    assert!(out.status.success(), "{}", text(&out));
    std::fs::read_to_string(csv).expect("batch csv")
}

/// `polyknee run --lockstep --no-record --duration 8 --csv CSV ARGS…`; the CSV text.
fn lockstep(t: &TestRun, csv: &Path, args: &[&str]) -> String {
    let csv_s = csv.display().to_string();
    let mut all = vec![
        "--lockstep",
        "--no-record",
        "--duration",
        DURATION,
        "--csv",
        &csv_s,
    ];
    all.extend_from_slice(args);
    let (out, _) = t.run(&all);
    assert!(out.status.success(), "{}", text(&out));
    std::fs::read_to_string(csv).expect("lockstep csv")
}

/// The first row where `a` and `b` differ (`None`: identical, same number of rows).
fn first_difference(a: &str, b: &str) -> Option<(usize, String, String)> {
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    (0..la.len().max(lb.len())).find_map(|i| {
        let (x, y) = (la.get(i).copied(), lb.get(i).copied());
        (x != y).then(|| {
            (
                i,
                x.unwrap_or("<none>").to_string(),
                y.unwrap_or("<none>").to_string(),
            )
        })
    })
}

/// Batch and lockstep with `inject` give the same rows; batch without it differs.
fn batch_equals_lockstep(tag: &str, inject: &str) {
    batch_equals_lockstep_on(tag, inject, &[]);
}

/// The sim-wire profile on links of its own: the EPOS4 and AMT203-V drivers against the
/// simulated devices (batch: on in-process links; lockstep: over UDP, on free ports).
fn wire_profile() -> Vec<String> {
    let mut args = vec![
        "--profile".to_string(),
        "profiles/sim-wire.toml".to_string(),
    ];
    for s in wire_sets() {
        args.push("--set".into());
        args.push(s);
    }
    args
}

/// [`batch_equals_lockstep`] on [`wire_profile`].
fn wire_batch_equals_lockstep(tag: &str, inject: &str) {
    let profile = wire_profile();
    let profile: Vec<&str> = profile.iter().map(String::as_str).collect();
    batch_equals_lockstep_on(tag, inject, &profile);
}

fn batch_equals_lockstep_on(tag: &str, inject: &str, profile: &[&str]) {
    let t = TestRun::new(tag);
    let mut args = profile.to_vec();
    args.extend(["--inject", inject]);
    let with = batch(&t, &t.dir.join("batch.csv"), &args);
    let ls = lockstep(&t, &t.dir.join("lockstep.csv"), &args);
    // 8 s at 500 Hz: ticks 0..=4000 and the header
    assert_eq!(with.lines().count(), 4002, "rows of the batch run");
    if let Some((i, b, l)) = first_difference(&with, &ls) {
        panic!(
            "--inject {inject}: batch and lockstep differ first at row {i}:\nbatch    {b}\nlockstep {l}"
        );
    }
    let without = batch(&t, &t.dir.join("clean.csv"), profile);
    let (i, _, _) = first_difference(&with, &without)
        .unwrap_or_else(|| panic!("--inject {inject} changed nothing in the batch rows"));
    // row i is tick i - 1 (the header is row 0); nothing changes before the fault at 5 s
    assert!(
        i > 2500,
        "--inject {inject}: batch rows differ from the clean run already at row {i}, before 5 s"
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn nan_commands_batch_equals_lockstep() {
    batch_equals_lockstep("inan", "controller:nan@5");
}

#[test]
fn frozen_encoder_batch_equals_lockstep() {
    batch_equals_lockstep("ifrz", "encoder:freeze@5");
}

#[test]
fn encoder_spike_batch_equals_lockstep() {
    batch_equals_lockstep("ispk", "encoder:spike@5");
}

/// The drive's position in the sim-wire CSV (`motor_position_inc`, column 15, from TPDO2)
/// follows the true rod (`true_rod_mm`, column 7), the torque (column 16) is a number; the
/// run is 8 s of the paper sine (the rod retracts and extends). See: #23.
fn motor_position_follows_the_rod(csv: &str) {
    let rows: Vec<(f64, i32, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[7].parse().expect("true_rod_mm"),
                f[15].parse().expect("motor_position_inc"),
                f[16].parse().expect("motor_torque_mnm"),
            )
        })
        .collect();
    assert!(rows.iter().all(|r| r.2.is_finite()), "motor_torque_mnm");
    let (first, last) = (rows[0], rows[rows.len() - 1]);
    let mut moved = 0;
    for w in rows.chunks(250).collect::<Vec<_>>().windows(2) {
        let (a, b) = (w[0][0], w[1][0]);
        if (b.0 - a.0).abs() > 2.0 {
            moved += 1;
            assert_eq!(b.0 > a.0, b.1.wrapping_sub(a.1) > 0, "{a:?} → {b:?}");
        }
    }
    assert!(moved > 4 && first.1 != last.1, "{first:?} {last:?}");
}

#[test]
fn sim_wire_batch_equals_lockstep_without_a_fault() {
    let t = TestRun::new("wcln");
    let args = wire_profile();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let b = batch(&t, &t.dir.join("batch.csv"), &args);
    let l = lockstep(&t, &t.dir.join("lockstep.csv"), &args);
    assert_eq!(b.lines().count(), 4002, "rows of the batch run");
    if let Some((i, b, l)) = first_difference(&b, &l) {
        panic!("sim-wire: batch and lockstep differ first at row {i}:\nbatch    {b}\nlockstep {l}");
    }
    motor_position_follows_the_rod(&b);
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn sim_wire_nan_commands_batch_equals_lockstep() {
    wire_batch_equals_lockstep("wnan", "controller:nan@5");
}

#[test]
fn sim_wire_frozen_encoder_batch_equals_lockstep() {
    wire_batch_equals_lockstep("wfrz", "encoder:freeze@5");
}

#[test]
fn sim_wire_encoder_spike_batch_equals_lockstep() {
    wire_batch_equals_lockstep("wspk", "encoder:spike@5");
}

#[test]
fn fused_frozen_encoder_batch_equals_lockstep() {
    batch_equals_lockstep_on(
        "ffrz",
        "encoder:freeze@5",
        &["--set", "controller.feedback=fused"],
    );
}

#[test]
fn sim_wire_fused_spike_batch_equals_lockstep() {
    let mut profile = wire_profile();
    profile.extend(["--set".to_string(), "controller.feedback=fused".to_string()]);
    let profile: Vec<&str> = profile.iter().map(String::as_str).collect();
    batch_equals_lockstep_on("wfspk", "encoder:spike@5", &profile);
}

#[test]
fn malformed_inject_is_refused_naming_the_argument_and_the_fix() {
    let t = TestRun::new("ibad");
    for cmd in ["batch", "run"] {
        for (bad, hint) in [
            ("controller:nan5", "--inject encoder:freeze@3"),
            (
                "encoder:nan@5",
                "controller:nan, encoder:freeze and encoder:spike",
            ),
            ("encoder:freeze@-2", "seconds ≥ 0"),
        ] {
            let out = t
                .polyknee()
                .args([cmd, "--quiet", "--lockstep", "--no-record", "--inject", bad])
                .output()
                .expect("polyknee");
            assert!(!out.status.success(), "{cmd} --inject {bad} accepted");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                err.contains("--inject") && err.contains(bad) && err.contains(hint),
                "{cmd} --inject {bad}: {err}"
            );
        }
    }
}
