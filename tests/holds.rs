//! The hold bound of the safety chain (issue #4), in real time: every fault of
//! `polyknee bench faults` (kill -9 of each of the five services, SIGSTOP of the controller)
//! once, and the actuator is commanded to hold within 2 deadlines of the faulted service's last
//! good sample (a dead motor service: within the drive's watchdog), the killed service is
//! restarted, the motor runs again and no shared memory is left behind.
//!
//! The bounds below add a generous margin for a loaded 2-core CI machine; the figures themselves
//! come from `polyknee bench faults --runs 20` (docs/SAFETY.md).

use polyknee_tests::{TestRun, text};

/// Scheduling slack allowed on top of the promised bound, ms.
const SLACK_MS: f64 = 40.0;

#[test]
fn every_fault_is_held_within_two_deadlines_and_recovers() {
    let t = TestRun::new("holds");
    let out = t
        .polyknee()
        .args(["bench", "faults", "--runs", "1", "--json"])
        .output()
        .expect("polyknee bench faults");
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    let figs: serde_json::Value = serde_json::from_str(line).expect("bench JSON");
    let figs = figs.as_array().expect("a list of faults");
    let names: Vec<&str> = figs.iter().filter_map(|f| f["fault"].as_str()).collect();
    for want in [
        "kill -9 encoder",
        "kill -9 planner",
        "kill -9 controller",
        "kill -9 motor",
        "kill -9 plant-sim",
        "SIGSTOP controller 200 ms",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    for f in figs {
        let name = f["fault"].as_str().unwrap_or("?");
        let num = |k: &str| f[k].as_f64().unwrap_or(f64::NAN);
        assert_eq!(f["runs"], 1, "{name}: no hold observed: {f}");
        let deadline = num("deadline_ms");
        let from_good = num("last_good_to_hold_max_ms");
        // a dead motor service commands nothing: the drive's watchdog (one "deadline" here)
        // or the restarted service stops the motor
        let bound = if name == "kill -9 motor" {
            deadline
        } else {
            2.0 * deadline
        };
        assert!(
            from_good <= bound + SLACK_MS,
            "{name}: hold {from_good} ms after the last good sample (bound {bound} ms + {SLACK_MS} ms slack): {f}"
        );
        assert!(
            num("recovery_max_ms").is_finite(),
            "{name}: the motor never ran again: {f}"
        );
        if name.starts_with("kill") {
            assert!(
                num("restart_max_ms").is_finite(),
                "{name}: not restarted: {f}"
            );
        }
        assert_eq!(f["stale_files"], 0, "{name}: stale shared memory: {f}");
    }
}
