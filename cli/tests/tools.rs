//! The tools `polyknee` exposes (crates polyknee-plot and polyknee-sweep) on the rows of the real
//! batch runner: a batch run drawn from its CSV, and the sweep's gain falling past the motor's
//! slew limit. Their unit tests (synthetic rows) are in the tool crates.

use std::path::PathBuf;

use polyknee_common::profile::Profile;
use polyknee_plot::{
    DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX, PlotArgs, PlotData, motor_limit_rpm, plot_main, png_size,
    render_png, titles,
};
use polyknee_supervisor::batch::run_batch;
use polyknee_supervisor::record::{Row, write_csv};
use polyknee_sweep::{
    Runner, RunnerError, SweepArgs, SweepController, bode, render_bode_png, run_sweep,
};

/// A fresh temp directory for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("polyknee-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create a temp dir");
    d
}

/// The batch runner as a sweep [`Runner`].
fn batch(p: &Profile) -> Result<Vec<Row>, RunnerError> {
    run_batch(p).map_err(RunnerError::from)
}

#[test]
fn plot_main_draws_a_batch_run_from_csv() {
    let dir = temp_dir("tools-plot-main");
    let profile = Profile::load(None, &["run.duration_s=4".into()]).expect("default profile");
    let rows = run_batch(&profile).expect("batch run");
    let csv = dir.join("run.csv");
    write_csv(&csv, &rows).expect("write csv");
    let args = PlotArgs {
        input: csv,
        width: 1000,
        height: 800,
        set: vec!["run.duration_s=4".into()],
        ..PlotArgs::default()
    };
    let out = plot_main(&args, None).expect("plot");
    assert_eq!(out, dir.join("run.png"));
    assert_eq!(png_size(&out), Some((1000, 800)));
    let (title, subtitle) = titles(&profile, &rows);
    assert!(title.contains("smc") && title.contains("sim"), "{title}");
    assert!(subtitle.contains("sine 0.1 Hz"), "{subtitle}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A real sweep in the batch runner: below the slew limit the knee follows (≈0 dB); past it
/// the 5000 rpm motor cannot keep up and the gain falls.
#[test]
fn batch_sweep_gain_falls_past_the_slew_limit() {
    let base = Profile::load(None, &[]).expect("default profile");
    let args = SweepArgs {
        freqs: vec![0.6, 0.1, 0.3],
        cycles: 1,
        settle_cycles: 1,
        check_lockstep: vec![0.3],
        ..SweepArgs::default()
    };
    let runner: Runner = &batch;
    let report = run_sweep(&base, &args, runner, Some(runner)).expect("sweep");
    println!("{}", report.table());
    let g: Vec<f64> = report.points.iter().map(|p| p.gain_db).collect();
    let f: Vec<f64> = report.points.iter().map(|p| p.freq_hz).collect();
    assert_eq!(f, vec![0.1, 0.3, 0.6], "ascending");
    assert!(g[0].abs() < 0.5, "0.1 Hz tracks: {g:?}");
    assert!(g[0] > g[1] && g[1] > g[2], "gain falls: {g:?}");
    assert!(g[2] < -3.0, "0.6 Hz is past the bandwidth: {g:?}");
    assert!(report.points[2].saturated_fraction > report.points[0].saturated_fraction);
    assert!(
        report.points.iter().all(|p| p.phase_deg < 0.0),
        "lag: {:?}",
        report.points
    );
    let f3 = report.minus_3db_hz.unwrap_or(f64::NAN);
    assert!(f3 > 0.1 && f3 < 0.6, "{f3}");
    assert_eq!(report.checks.len(), 1);
    let (cf, b, l) = report.checks[0];
    assert_eq!((cf, b), (0.3, g[1]));
    assert_eq!(b, l, "the same runner gives the same gain");

    let dir = temp_dir("tools-sweep-bode");
    let png = dir.join("bode.png");
    render_bode_png(&report, &png, "test sweep").expect("bode");
    assert_eq!(png_size(&png), Some(bode::BODE_SIZE_PX));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Draws the paper's 30 s experiment for a look:
/// `cargo test -p polyknee --test tools -- --ignored --nocapture demo`.
#[test]
#[ignore = "writes a figure to the temp dir for a look"]
fn demo_figure_of_the_default_run() {
    for kind in ["smc", "pid"] {
        let profile = Profile::load(None, &[format!("controller.kind={kind}")]).expect("profile");
        let rows = run_batch(&profile).expect("batch run");
        let (title, subtitle) = titles(&profile, &rows);
        let data = PlotData::from_rows(title, subtitle, &rows, motor_limit_rpm(&profile));
        let path = std::env::temp_dir().join(format!("polyknee-demo-{kind}.png"));
        let t0 = std::time::Instant::now();
        render_png(&data, &path, DEFAULT_WIDTH_PX, DEFAULT_HEIGHT_PX).expect("render");
        println!(
            "{} ({} rows) in {:.3} s",
            path.display(),
            rows.len(),
            t0.elapsed().as_secs_f64()
        );
    }
}

/// The measurement of the sweep: the default sweep for smc and pid in a release build,
/// `cargo test --release -p polyknee --test tools -- --ignored --nocapture default_sweep`.
#[test]
#[ignore = "minutes in a debug build; run with --release"]
fn default_sweep_smc_and_pid() {
    let base = Profile::load(None, &[]).expect("default profile");
    for c in [SweepController::Smc, SweepController::Pid] {
        let args = SweepArgs {
            controller: Some(c),
            ..SweepArgs::default()
        };
        let report = run_sweep(&base, &args, &batch, None).expect("sweep");
        println!("controller {c:?}\n{}", report.table());
        let png = std::env::temp_dir().join(format!("polyknee-bode-{c:?}.png").to_lowercase());
        render_bode_png(&report, &png, &format!("default sweep, {c:?}")).expect("bode");
        println!("  figure {}", png.display());
    }
}
