//! Multi-process tests of the foundation (issue #2): the five services as separate processes on
//! their own iceoryx2 domain, in deterministic lockstep.

use std::process::Stdio;
use std::time::{Duration, Instant};

use polyknee_tests::{TestRun, signal, text};

fn num(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("summary has no number `{k}`: {v}"))
}

#[test]
fn smc_tracks_the_paper_sine_in_lockstep() {
    let t = TestRun::new("smc");
    let (out, summary) = t.run(&["--lockstep"]);
    assert!(out.status.success(), "{}", text(&out));
    let s = summary.expect("summary JSON");
    assert_eq!(s["controller"], "smc");
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["samples"], 15001, "30 s at 500 Hz, ticks 0..=15000");
    assert_eq!(
        num(&s, "error_window_start_s"),
        10.0,
        "the paper's transient (t < 10 s) is excluded: {s}"
    );
    let max = num(&s, "max_abs_error_deg");
    let rms = num(&s, "rms_error_deg");
    eprintln!("SMC lockstep: max {max:.4} deg, rms {rms:.4} deg");
    assert!(
        max <= 0.2,
        "SMC max error {max} deg over t>=10 s exceeds 0.2 deg\n{s}"
    );
    assert!(rms < max);
    assert_eq!(s["deadline_misses"], 0);
    // ordered shutdown: the motor's last word was a commanded hold
    assert_eq!(s["shutdown_hold_confirmed"], true, "{s}");
    // every reader reports the timing of its inputs (the control chain's topics at least)
    let inputs = s["inputs"].as_array().expect("inputs");
    for (svc, topic) in [
        ("controller", "polyknee/encoder"),
        ("controller", "polyknee/reference"),
        ("motor", "polyknee/motor/command"),
        ("planner", "polyknee/encoder"),
        ("plant-sim", "polyknee/motor/state"),
    ] {
        let i = inputs
            .iter()
            .find(|i| i["service"] == svc && i["topic"] == topic)
            .unwrap_or_else(|| panic!("no timing for {svc} <- {topic}: {s}"));
        assert!(
            i["samples"].as_u64().unwrap_or(0) >= 15000,
            "{svc} <- {topic}: {i}"
        );
        assert_eq!(i["misses"], 0, "lockstep never checks deadlines: {i}");
    }
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

/// The PID baseline tracks the same sine, and is reported beside the SMC: both bounds sit ~40 %
/// above the figures measured in lockstep (PID max 0.2133 deg, RMS 0.0803 deg; SMC max
/// 0.1722 deg, RMS 0.0617 deg), so a regression of either law fails here.
#[test]
fn smc_tracks_the_paper_sine_at_1_khz_in_lockstep() {
    let t = TestRun::new("smc1k");
    let (out, summary) = t.run(&["--lockstep", "--set", "run.rate_hz=1000"]);
    assert!(out.status.success(), "{}", text(&out));
    let s = summary.expect("summary JSON");
    assert_eq!(s["rate_hz"], 1000, "{s}");
    assert_eq!(s["samples"], 30001, "30 s at 1 kHz, ticks 0..=30000");
    let max = num(&s, "max_abs_error_deg");
    eprintln!(
        "SMC lockstep at 1 kHz: max {max:.4} deg, rms {:.4} deg",
        num(&s, "rms_error_deg")
    );
    assert!(
        max <= 0.2,
        "SMC at 1 kHz: max error {max} deg > 0.2 deg\n{s}"
    );
    assert_eq!(s["deadline_misses"], 0);
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn pid_run_completes_and_is_reported_beside_smc() {
    let t = TestRun::new("pid");
    let (out, summary) = t.run(&["--lockstep", "--set", "controller.kind=pid"]);
    assert!(out.status.success(), "{}", text(&out));
    let s = summary.expect("summary JSON");
    assert_eq!(s["controller"], "pid");
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["samples"], 15001, "30 s at 500 Hz, ticks 0..=15000");
    assert_eq!(num(&s, "error_window_start_s"), 10.0, "{s}");
    let (max, rms) = (num(&s, "max_abs_error_deg"), num(&s, "rms_error_deg"));
    eprintln!("PID lockstep: max {max:.4} deg, rms {rms:.4} deg");
    assert!(
        max <= 0.3,
        "PID max error {max} deg over t>=10 s exceeds 0.3 deg (measured 0.2133)\n{s}"
    );
    assert!(
        rms <= 0.12,
        "PID RMS error {rms} deg over t>=10 s exceeds 0.12 deg (measured 0.0803)\n{s}"
    );
    assert!(rms > 0.0 && rms < max, "{s}");
    assert_eq!(s["deadline_misses"], 0);
    let (out_smc, smc) = t.run(&["--lockstep"]);
    assert!(out_smc.status.success(), "{}", text(&out_smc));
    let smc = smc.expect("SMC summary JSON");
    assert_eq!(smc["controller"], "smc");
    let smc_rms = num(&smc, "rms_error_deg");
    eprintln!(
        "SMC beside it: max {:.4} deg, rms {smc_rms:.4} deg",
        num(&smc, "max_abs_error_deg")
    );
    assert!(
        smc_rms < rms,
        "the SMC tracks better than the PID baseline: SMC RMS {smc_rms} deg, PID RMS {rms} deg"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("controller") && stdout.contains("pid"),
        "{stdout}"
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn two_lockstep_runs_are_identical_and_equal_the_batch_run() {
    let t = TestRun::new("det");
    let args = |csv: &std::path::Path| {
        vec![
            "--lockstep".to_string(),
            "--duration".into(),
            "12".into(),
            "--csv".into(),
            csv.display().to_string(),
        ]
    };
    let (a_csv, b_csv, c_csv) = (
        t.dir.join("a.csv"),
        t.dir.join("b.csv"),
        t.dir.join("c.csv"),
    );
    let a_args = args(&a_csv);
    let (out_a, sa) = t.run(&a_args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out_a.status.success(), "{}", text(&out_a));
    let b_args = args(&b_csv);
    let (out_b, sb) = t.run(&b_args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out_b.status.success(), "{}", text(&out_b));
    let (mut sa, mut sb) = (sa.expect("summary a"), sb.expect("summary b"));
    for s in [&mut sa, &mut sb] {
        let o = s.as_object_mut().expect("object");
        o.remove("wall_s");
        o.remove("sim_speed");
        // sample ages and slack are wall-clock transport figures, and the samples counted by
        // the last heartbeat before the end depend on when it went out; the list itself, its
        // order (service, topic), deadlines and misses are the run's
        for i in o["inputs"].as_array_mut().expect("inputs").iter_mut() {
            let i = i.as_object_mut().expect("input");
            for wall in ["samples", "age_last_us", "age_max_us", "slack_min_us"] {
                i.remove(wall);
            }
        }
    }
    assert_eq!(
        sa, sb,
        "summaries differ apart from wall time and transport timing"
    );
    let inputs: Vec<(String, String)> = sa["inputs"]
        .as_array()
        .expect("inputs")
        .iter()
        .map(|i| (i["service"].to_string(), i["topic"].to_string()))
        .collect();
    let mut sorted = inputs.clone();
    sorted.sort();
    assert_eq!(inputs, sorted, "inputs in (service, topic) order");
    assert!(inputs.len() >= 5, "{inputs:?}");
    let a = std::fs::read_to_string(&a_csv).expect("csv a");
    let b = std::fs::read_to_string(&b_csv).expect("csv b");
    if let Some((i, (la, lb))) = a
        .lines()
        .zip(b.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
    {
        panic!("runs differ first at row {i}:\n{la}\n{lb}");
    }
    // 12 s at 500 Hz: ticks 0..=6000 and the header, in both runs
    assert_eq!(a.lines().count(), 6002, "rows of run a");
    assert_eq!(b.lines().count(), 6002, "rows of run b");
    assert_eq!(
        a.lines().next(),
        Some(
            "t_s,ref_knee_deg,knee_deg,true_knee_deg,error_deg,ref_rod_mm,rod_mm,true_rod_mm,\
             motor_rpm,cmd_rpm,p1_bar,p2_bar,s_mm_s2,saturated,flags,motor_position_inc,\
             motor_torque_mnm,fused_rod_mm"
        ),
        "CSV header"
    );
    assert_motor_position_follows_the_rod(&a);
    // the batch runner closes the same cores in one process: the same rows
    let out_c = t
        .polyknee()
        .args(["batch", "--quiet", "--duration", "12", "--csv"])
        .arg(&c_csv)
        .output()
        .expect("batch");
    assert!(out_c.status.success(), "{}", text(&out_c));
    let c = std::fs::read_to_string(&c_csv).expect("csv c");
    if let Some((i, (la, lc))) = a
        .lines()
        .zip(c.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
    {
        panic!("lockstep and batch differ first at row {i}:\n{la}\n{lc}");
    }
    assert_eq!(c.lines().count(), 6002, "rows of the batch run");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

/// The drive's motor position in a CSV (`motor_position_inc`, column 15) follows the true rod
/// (`true_rod_mm`, column 7): over every half second in which the rod moved by more than 2 mm
/// it moved the same way (increments grow as the rod extends), and the torque column is a
/// number. See: #23.
fn assert_motor_position_follows_the_rod(csv: &str) {
    let rows: Vec<(f64, i32, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let rod: f64 = f[7].parse().expect("true_rod_mm");
            let pos: i32 = f[15].parse().expect("motor_position_inc");
            let torque: f64 = f[16].parse().expect("motor_torque_mnm");
            (rod, pos, torque)
        })
        .collect();
    assert!(rows.iter().any(|r| r.1 != 0), "motor_position_inc is all 0");
    assert!(
        rows.iter().all(|r| r.2.is_finite()),
        "motor_torque_mnm not a number"
    );
    let (mut extending, mut retracting) = (0, 0);
    for w in rows.chunks(250).collect::<Vec<_>>().windows(2) {
        let (a, b) = (w[0][0], w[1][0]);
        let (d_rod, d_pos) = (b.0 - a.0, b.1.wrapping_sub(a.1));
        if d_rod.abs() < 2.0 {
            continue;
        }
        assert_eq!(
            d_rod > 0.0,
            d_pos > 0,
            "rod {:.3} → {:.3} mm but motor position {} → {} inc",
            a.0,
            b.0,
            a.1,
            b.1
        );
        if d_rod > 0.0 {
            extending += 1;
        } else {
            retracting += 1;
        }
    }
    assert!(extending > 0 && retracting > 0, "{extending} {retracting}");
}

#[test]
fn bad_profiles_fail_clearly_and_start_nothing() {
    let t = TestRun::new("bad");
    let cases = [
        (
            "[controller]\nlamda = 3\n",
            "unknown key `controller.lamda`",
        ),
        (
            "[run]\nrate_hz = 5\n",
            "`run.rate_hz`: 5 Hz is outside 100..=2000 Hz",
        ),
        ("[planner]\nmax_knee_deg = 170\n", "`planner.max_knee_deg`"),
        ("[run]\nduration_s = \"long\"\n", "`run.duration_s`"),
        ("[run\n", "not valid TOML"),
        (
            "# a comment\n[controller]\nkind = \"fuzzy\"\n",
            ":3: `controller.kind` = \"fuzzy\" is not allowed; expected one of \"smc\", \"pid\", \"open-loop\"",
        ),
        (
            "[kinematics]\nbranch = \"left\"\n",
            ":2: `kinematics.branch` = \"left\" is not allowed; expected \"plus\" or \"minus\"",
        ),
    ];
    for (i, (body, expect)) in cases.iter().enumerate() {
        let path = t.dir.join(format!("bad{i}.toml"));
        std::fs::write(&path, body).expect("write profile");
        let (out, summary) = t.run(&["--lockstep", "--profile", path.to_str().expect("utf8")]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert!(err.contains(expect), "expected `{expect}` in:\n{err}");
        assert!(
            err.contains(&format!("bad{i}.toml")),
            "the message names the file:\n{err}"
        );
        assert!(summary.is_none());
        assert!(
            t.leftovers().is_empty(),
            "a bad profile must start nothing: {:?}",
            t.leftovers()
        );
        assert_no_service_started(&t.dir);
    }
    // a bad --set (or flag) is blamed on the argument, not on the profile file
    for (args, expect) in [
        (
            &["--set", "controller.kind=fuzzy"][..],
            "--set controller.kind=fuzzy: `controller.kind` = \"fuzzy\" is not allowed; \
             expected one of \"smc\", \"pid\", \"open-loop\"",
        ),
        (
            &["--set", "run.rate_hz=5"][..],
            "--set run.rate_hz=5: `run.rate_hz`: 5 Hz is outside 100..=2000 Hz",
        ),
        (
            &["--duration", "0"][..],
            "--set run.duration_s=0: `run.duration_s`: 0 s is outside",
        ),
    ] {
        let (out, summary) = t.run(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert!(err.contains(expect), "expected `{expect}` in:\n{err}");
        assert!(
            !err.contains("sim.toml"),
            "a bad argument is not the profile's fault:\n{err}"
        );
        assert!(summary.is_none());
        assert!(t.leftovers().is_empty(), "{:?}", t.leftovers());
        assert_no_service_started(&t.dir);
    }
}

/// No `<service>.pid` file anywhere under `dir` (the run's work directories): the supervisor
/// spawned no service process.
fn assert_no_service_started(dir: &std::path::Path) {
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                assert!(
                    path.extension().is_none_or(|e| e != "pid"),
                    "a service was started: {}",
                    path.display()
                );
            }
        }
    }
}

fn wait_for_log(path: &std::path::Path, needle: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let s = std::fs::read_to_string(path).unwrap_or_default();
        if s.contains(needle) || t0.elapsed() > limit {
            return s;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_lone_service_waits_and_says_what_for_and_a_second_commander_is_refused() {
    let t = TestRun::new("lone");
    let log1 = t.dir.join("controller1.log");
    let mut first = t
        .service("controller")
        .env("RUST_LOG", "info")
        .stderr(std::fs::File::create(&log1).expect("log"))
        .stdout(Stdio::null())
        .spawn()
        .expect("start controller");
    let s = wait_for_log(
        &log1,
        "waiting for the start command",
        Duration::from_secs(20),
    );
    assert!(
        s.contains("`polyknee/run/control`") && s.contains(&t.domain),
        "a lone service says which topic it waits for:\n{s}"
    );
    let second = t.service("controller").output().expect("second controller");
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        !second.status.success(),
        "a second commander must fail: {}",
        text(&second)
    );
    assert!(
        err.contains("polyknee/motor/command") && err.contains("one commander only"),
        "{err}"
    );
    // SIGTERM: the first leaves cleanly
    signal(first.id(), 15);
    let status = first.wait().expect("wait");
    assert!(status.success(), "controller exit on SIGTERM: {status}");
    // Both controllers are gone and neither left a service, port or node resource behind.
    // What remains is iceoryx2's persistent global management segment of the domain (its node
    // counter, `<prefix>…node.<version>.global_mgmt`), which iceoryx2 keeps by design and which
    // only a sole user may remove: `polyknee run` removes it after its graph is stopped, as
    // `remove_files` does here.
    let d = polyknee_runtime::ipc::Domain::new(&t.domain).expect("domain");
    assert!(
        d.cleanup_dead_nodes().is_empty(),
        "no controller died without cleaning up"
    );
    let left = t.leftovers();
    assert!(
        left.iter()
            .all(|f| f.to_string_lossy().ends_with(".global_mgmt")),
        "stale files after both controllers ended: {left:?}"
    );
    d.remove_files();
    assert!(t.leftovers().is_empty(), "{:?}", t.leftovers());
}
