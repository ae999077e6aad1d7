//! CAN faults on the sim-wire profile (issue #16, item 2), in real time: every CAN frame of the
//! motor service dropped (`motor:can-drop@3`) or held back and delivered late in order
//! (`motor:can-delay@3`) for `inject.can_window_ms`. The simulated EPOS4's RPDO watchdog
//! (0x8250) stops the motor within its timeout and quick-stop ramp, the leg stays inside the
//! soft limits, the motor service re-enables the drive by itself once the link is back, and
//! tracking recovers (docs/SAFETY.md).
//!
//! Parallel tests load this 2-core machine: as `tests/wire.rs`, the watchdogs get room for
//! scheduling hiccups (RPDO watchdog 3 × 50 ms, accepted for the simulated drive only; host
//! feedback 50 cycles; heartbeat consumer 250 ms), and the window (400 ms) is longer than
//! all of them, so each acts as with the default 6 ms / 100 ms watchdogs and a 150 ms window.

use polyknee_tests::{TestRun, read_csv, text, wire_sets};

/// Scheduling slack allowed on top of the promised bound, ms (as `tests/holds.rs`).
const SLACK_MS: f64 = 40.0;

/// The window starts here, s.
const FAULT_AT_S: f64 = 3.0;

/// The drive's RPDO timeout here: 3 × `drive.interpolation_period_ms` = 50 ms, ms.
const RPDO_TIMEOUT_MS: f64 = 150.0;

/// Watchdogs with room for a loaded machine, and a window longer than them.
const RELAXED: [&str; 4] = [
    "drive.interpolation_period_ms=50",
    "drive.feedback_timeout_cycles=50",
    "drive.consumer_heartbeat_ms=250",
    "inject.can_window_ms=400",
];

const T: usize = 0;
const TRUE_KNEE: usize = 3;
const TRUE_ROD_MM: usize = 7;
/// The motor service's reported speed (the drive's last TPDO: stale while the link is down),
/// rpm; only its value at the window's start is used.
const MOTOR_RPM: usize = 8;

/// The leg stands: the true rod moves less than this over [`STAND_ROWS`] rows (20 ms at
/// 500 Hz), mm (≈ 70 motor rpm; 5000 rpm move it 0.7 mm in 20 ms).
const STAND_MM: f64 = 0.01;
const STAND_ROWS: usize = 10;

/// Real-time runs of this file take turns: six processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// What one run with `fault` showed.
struct Seen {
    /// From the window's start to the drive standing, ms.
    hold_ms: f64,
    /// The bound for it: the RPDO timeout + the quick-stop ramp from the speed then, ms.
    bound_ms: f64,
    motor_log: String,
}

fn run_with(tag: &str, fault: &str) -> Seen {
    let _one_at_a_time = serial();
    let t = TestRun::new(tag);
    let work = t.dir.join("work");
    let summary = t.dir.join("summary.json");
    let csv = t.dir.join("run.csv");
    let mut sets = wire_sets();
    sets.push("run.settle_s=7.5".to_string());
    let mut cmd = t.polyknee();
    cmd.args(["run", "--quiet", "--profile", "profiles/sim-wire.toml"])
        .args(["--duration", "10", "--inject", fault])
        .arg("--work-dir")
        .arg(&work)
        .arg("--summary")
        .arg(&summary)
        .arg("--csv")
        .arg(&csv);
    for s in sets.iter().map(String::as_str).chain(RELAXED) {
        cmd.args(["--set", s]);
    }
    let out = cmd.output().expect("polyknee run");
    assert!(out.status.success(), "{fault}: {}", text(&out));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    let rows = read_csv(&csv);
    let motor_log = std::fs::read_to_string(work.join("motor.log")).unwrap_or_default();
    let plant_log = std::fs::read_to_string(work.join("plant-sim.log")).unwrap_or_default();
    // the drive's own watchdog acted (its EMCY is logged in hex by plant-sim)
    assert!(
        plant_log.contains("EMCY 0x8250"),
        "{fault}: the simulated drive raised no RPDO timeout:\n{plant_log}"
    );
    // the leg never left the soft limits (profile: 2..=88 deg)
    for r in &rows {
        assert!(
            (2.0..=88.0).contains(&r[TRUE_KNEE]),
            "{fault}: true knee {} deg at {} s",
            r[TRUE_KNEE],
            r[T]
        );
    }
    // the drive stood within its RPDO timeout and quick-stop ramp of the window's start
    let from = rows
        .iter()
        .position(|r| r[T] >= FAULT_AT_S - 1e-9)
        .expect("a row at the fault");
    let rpm_then = rows[from][MOTOR_RPM].abs();
    let bound_ms = RPDO_TIMEOUT_MS + rpm_then / 60_000.0 * 1e3;
    let stand = (from..rows.len().saturating_sub(STAND_ROWS))
        .find(|&i| (rows[i + STAND_ROWS][TRUE_ROD_MM] - rows[i][TRUE_ROD_MM]).abs() < STAND_MM)
        .expect("the leg never stood after the fault");
    let hold_ms = (rows[stand][T] - FAULT_AT_S) * 1e3;
    assert!(
        hold_ms <= bound_ms + SLACK_MS,
        "{fault}: the leg stood {hold_ms:.1} ms after the window's start (bound {bound_ms:.1} ms + {SLACK_MS} ms)"
    );
    // recovered by itself: the drive re-enabled, tracking back near the lockstep figure
    assert!(
        motor_log.contains("re-enabled after a CAN link fault"),
        "{fault}: the motor service did not re-enable the drive:\n{motor_log}"
    );
    let max = s["max_abs_error_deg"].as_f64().expect("max");
    assert!(
        max < 1.0,
        "{fault}: tracking did not recover: {max} deg\n{s}"
    );
    assert_eq!(s["shutdown_hold_confirmed"], true, "{fault}: {s}");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
    eprintln!(
        "{fault}: stood {hold_ms:.1} ms after the window's start (bound {bound_ms:.1} ms), max error over t >= 7.5 s {max:.3} deg"
    );
    Seen {
        hold_ms,
        bound_ms,
        motor_log,
    }
}

#[test]
fn dropped_can_frames_stop_the_drive_hold_the_leg_and_the_drive_is_re_enabled() {
    let seen = run_with("can_drop", "motor:can-drop@3");
    assert!(seen.hold_ms <= seen.bound_ms + SLACK_MS);
    assert!(
        seen.motor_log.contains("CAN drop window closed"),
        "{}",
        seen.motor_log
    );
}

#[test]
fn delayed_can_frames_stop_the_drive_hold_the_leg_and_the_drive_is_re_enabled() {
    let seen = run_with("can_delay", "motor:can-delay@3");
    assert!(seen.hold_ms <= seen.bound_ms + SLACK_MS);
    assert!(
        seen.motor_log.contains("CAN delay window closed"),
        "{}",
        seen.motor_log
    );
    assert!(
        !seen.motor_log.contains(", 0 held back"),
        "frames were held back: {}",
        seen.motor_log
    );
}

#[test]
fn a_can_fault_on_a_motor_without_can_is_refused_naming_the_fix() {
    let t = TestRun::new("can_sim");
    let out = t
        .polyknee()
        .args(["run", "--quiet", "--lockstep", "--no-record"])
        .args(["--inject", "motor:can-drop@3"])
        .output()
        .expect("polyknee");
    assert!(!out.status.success(), "accepted on the model-level motor");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("inject.faults") && err.contains("services.motor = \"epos4\""),
        "{err}"
    );
}
