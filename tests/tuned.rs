//! A profile overlay written by `polyknee tune` runs through the five processes (lockstep) and
//! gives the rows `polyknee batch` gives with it.

use polyknee_tests::{TestRun, text};

#[test]
fn a_tuned_overlay_runs_through_the_five_processes_as_in_batch() {
    let t = TestRun::new("tuned");
    let lib = t.dir.join("scenarios");
    std::fs::create_dir_all(&lib).expect("dir");
    std::fs::copy(
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/paper-hardware.toml"
        ),
        lib.join("paper-hardware.toml"),
    )
    .expect("copy scenario");
    let overlay = t.dir.join("tuned.toml");
    let out = t
        .polyknee()
        .args([
            "tune",
            "--controller",
            "smc",
            "--budget",
            "6",
            "--seed",
            "2",
            "--check-rigs",
            "0",
        ])
        .args(["--set", "run.duration_s=11.0", "--quiet", "--scenarios"])
        .arg(&lib)
        .arg("--out")
        .arg(&overlay)
        .output()
        .expect("polyknee tune");
    assert!(out.status.success(), "{}", text(&out));
    let file = std::fs::read_to_string(&overlay).expect("overlay");
    assert!(
        file.contains("[tuned]") && file.contains("[controller.smc]"),
        "{file}"
    );

    let (a, b) = (t.dir.join("lockstep.csv"), t.dir.join("batch.csv"));
    let profile = overlay.display().to_string();
    let a_arg = a.display().to_string();
    let args = [
        "--lockstep",
        "--no-record",
        "--profile",
        &profile,
        "--duration",
        "4",
        "--csv",
        &a_arg,
    ];
    let (out, summary) = t.run(&args);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        summary.expect("summary")["profile"].as_str(),
        Some("tuned-smc")
    );
    let out = t
        .polyknee()
        .args([
            "batch",
            "--quiet",
            "--profile",
            &profile,
            "--duration",
            "4",
            "--csv",
        ])
        .arg(&b)
        .output()
        .expect("batch");
    assert!(out.status.success(), "{}", text(&out));
    let (la, lb) = (
        std::fs::read_to_string(&a).expect("lockstep csv"),
        std::fs::read_to_string(&b).expect("batch csv"),
    );
    assert_eq!(la.lines().count(), 2002, "4 s at 500 Hz and the header");
    if let Some((i, (x, y))) = la
        .lines()
        .zip(lb.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
    {
        panic!("lockstep and batch differ first at row {i}:\n{x}\n{y}");
    }
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
