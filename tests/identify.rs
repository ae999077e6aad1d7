//! `polyknee identify`: a rig hidden behind `--set` values, excited and recorded through the
//! five processes in lockstep, is recovered from what a rig measures, and the identified
//! overlay predicts the hidden rig's 30 s experiment; poor recordings are refused with the
//! documented messages and no overlay is written.

use std::path::{Path, PathBuf};

use polyknee_tests::{TestRun, text};

/// The hidden rig: a motor that reaches 4200 rpm under load (the drive is configured for 5000),
/// worn seals leaking ×2.5, 40 N of seal friction, 1 % of free air, a 3 kg leg.
const HIDDEN: [&str; 10] = [
    "disturbance.drive.loaded_speed_limit_rpm=4200",
    "disturbance.wear.enabled=true",
    "disturbance.wear.leakage_factor=2.5",
    "disturbance.seal_friction.enabled=true",
    "disturbance.seal_friction.coulomb_n=40",
    "disturbance.seal_friction.breakaway_n=60",
    "disturbance.air.enabled=true",
    "disturbance.air.free_air_fraction=0.01",
    "disturbance.gravity.enabled=true",
    "disturbance.gravity.mass_kg=3",
];

fn sets(extra: &[&str]) -> Vec<String> {
    HIDDEN
        .iter()
        .chain(extra)
        .flat_map(|s| ["--set".to_string(), s.to_string()])
        .collect()
}

/// Records `polyknee run --lockstep` with `args` and returns its run directory.
fn record(t: &TestRun, args: &[String]) -> PathBuf {
    let before = run_dirs(t);
    let out = t
        .polyknee()
        .args(["run", "--lockstep", "--quiet"])
        .arg("--work-dir")
        .arg(t.dir.join(format!("work-{}", before.len())))
        .args(args)
        .output()
        .expect("polyknee run");
    assert!(out.status.success(), "{}", text(&out));
    run_dirs(t)
        .into_iter()
        .find(|d| !before.contains(d))
        .expect("a new run directory")
}

fn run_dirs(t: &TestRun) -> Vec<PathBuf> {
    std::fs::read_dir(t.dir.join("runs"))
        .map(|r| r.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default()
}

fn identify(t: &TestRun, dir: &Path, args: &[&str]) -> std::process::Output {
    t.polyknee()
        .arg("identify")
        .arg(dir)
        .args(["--quiet"])
        .args(args)
        .output()
        .expect("polyknee identify")
}

fn param<'a>(report: &'a serde_json::Value, key: &str) -> &'a serde_json::Value {
    report["parameters"]
        .as_array()
        .and_then(|a| a.iter().find(|p| p["key"] == key))
        .unwrap_or_else(|| panic!("{key} in {report}"))
}

/// The 30 s experiment's max and RMS error of `polyknee batch` with `args`.
fn experiment(t: &TestRun, args: &[String]) -> (f64, f64) {
    let summary = t.dir.join(format!("batch-{}.json", args.len()));
    let out = t
        .polyknee()
        .args(["batch", "--quiet", "--summary"])
        .arg(&summary)
        .args(args)
        .output()
        .expect("polyknee batch");
    assert!(out.status.success(), "{}", text(&out));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    (
        s["max_abs_error_deg"].as_f64().expect("max"),
        s["rms_error_deg"].as_f64().expect("rms"),
    )
}

#[test]
fn a_hidden_rig_is_recovered_and_its_experiment_predicted() {
    hidden_rig_case("identify", &[]);
}

#[test]
fn a_recording_through_the_wire_protocols_identifies_as_well() {
    // the EPOS4 driver on the simulated EPOS4 (CANopen over cannelloni) and the AMT203-V
    // driver on the simulated encoder (SPI frames)
    let mut args = vec![
        "--profile".to_string(),
        "profiles/sim-wire.toml".to_string(),
    ];
    for s in polyknee_tests::wire_sets() {
        args.extend(["--set".to_string(), s]);
    }
    hidden_rig_case("identify_wire", &args);
}

/// The hidden rig recorded on `profile_args`, identified, and its experiment predicted.
fn hidden_rig_case(tag: &str, profile_args: &[String]) {
    let t = TestRun::new(tag);
    let mut args = profile_args.to_vec();
    args.extend(sets(&["planner.kind=excitation", "run.duration_s=120"]));
    let dir = record(&t, &args);
    let overlay = t.dir.join("o.toml");
    let out = identify(
        &t,
        &dir,
        &["--json", "--out", overlay.to_str().expect("path")],
    );
    assert!(out.status.success(), "{}", text(&out));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json report");
    let within = |key: &str, truth: f64, tol: f64| {
        let p = param(&report, key);
        let v = p["value"].as_f64().expect("value");
        assert_eq!(p["identifiable"], true, "{key}: {p}");
        assert!(
            ((v - truth) / truth).abs() <= tol,
            "{key}: {v} vs the hidden {truth} (±{} %)",
            100.0 * tol
        );
    };
    within("motor.max_speed_rpm", 4200.0, 0.05);
    within("disturbance.gravity.mass_kg", 3.0, 0.15);
    within("disturbance.wear.leakage_factor", 2.5, 0.25);
    within("disturbance.seal_friction.coulomb_n", 40.0, 0.25);
    let file = std::fs::read_to_string(&overlay).expect("overlay");
    assert!(
        file.contains("[identified]") && file.contains("max_speed_rpm"),
        "{file}"
    );
    // the paper's 30 s experiment on the identified overlay and on the hidden rig
    let hidden: Vec<String> = sets(&[]);
    let (max_h, rms_h) = experiment(&t, &hidden);
    let (max_i, rms_i) = experiment(
        &t,
        &["--profile".to_string(), overlay.display().to_string()],
    );
    assert!(
        ((max_i - max_h) / max_h).abs() <= 0.15 && ((rms_i - rms_h) / rms_h).abs() <= 0.15,
        "identified {max_i} / {rms_i} deg vs hidden {max_h} / {rms_h} deg"
    );
}

#[test]
fn the_papers_sine_does_not_excite_the_speed_limit_and_writes_nothing_unless_forced() {
    let t = TestRun::new("identify_sine");
    // the paper's rig and sine: the motor never reaches its limit (a heavier rig does)
    let dir = record(&t, &["--set".into(), "run.duration_s=70".into()]);
    let overlay = t.dir.join("o.toml");
    let o = overlay.to_str().expect("path");
    let out = identify(&t, &dir, &["--out", o]);
    let msg = text(&out);
    assert_eq!(out.status.code(), Some(1), "{msg}");
    assert!(
        msg.contains("motor.max_speed_rpm")
            && msg.contains("not identifiable")
            && msg.contains("planner.kind = \"excitation\""),
        "{msg}"
    );
    assert!(!overlay.exists(), "an overlay was written: {msg}");
    let out = identify(&t, &dir, &["--out", o, "--force"]);
    assert!(out.status.success(), "{}", text(&out));
    let file = std::fs::read_to_string(&overlay).expect("forced overlay");
    assert!(
        !file.contains("max_speed_rpm =") && file.contains("not_identifiable"),
        "{file}"
    );
}

#[test]
fn short_recordings_missing_signals_and_unknown_parameters_are_named() {
    let t = TestRun::new("identify_bad");
    let dir = record(&t, &sets(&["run.duration_s=20"]));
    let out = identify(&t, &dir, &[]);
    let msg = text(&out);
    assert!(!out.status.success());
    assert!(
        msg.contains("identify needs at least 60 s") && msg.contains("--duration 120"),
        "{msg}"
    );

    let out = identify(&t, &dir, &["--params", "motor.nope"]);
    let msg = text(&out);
    assert!(
        !out.status.success()
            && msg.contains("unknown parameter `motor.nope`")
            && msg.contains("disturbance.gravity.mass_kg"),
        "{msg}"
    );

    // the same run without the drive's states: its recording less `polyknee/motor/state`
    let bare = t.dir.join("no-drive");
    std::fs::create_dir_all(&bare).expect("dir");
    std::fs::copy(
        dir.join("profile.resolved.toml"),
        bare.join("profile.resolved.toml"),
    )
    .expect("profile");
    let n = copy_without(
        &dir.join("run.mcap"),
        &bare.join("run.mcap"),
        "polyknee/motor/state",
    );
    assert!(n > 0, "nothing copied");
    let out = identify(&t, &bare, &[]);
    let msg = text(&out);
    assert!(
        !out.status.success()
            && msg.contains("polyknee/motor/state")
            && msg.contains("motor.max_speed_rpm")
            && msg.contains("the drive's speed"),
        "{msg}"
    );
}

/// Copies the MCAP file `from` to `to` without the messages of `topic` (with the crate
/// `mcap`, not ours); returns the messages copied.
fn copy_without(from: &Path, to: &Path, topic: &str) -> usize {
    let bytes = std::fs::read(from).expect("read the recording");
    let file = std::io::BufWriter::new(std::fs::File::create(to).expect("create"));
    let mut w = mcap::Writer::new(file).expect("mcap writer");
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).expect("mcap stream") {
        let m = m.expect("a message");
        if m.channel.topic != topic {
            w.write(&m).expect("write");
            n += 1;
        }
    }
    w.finish().expect("finish");
    n
}
