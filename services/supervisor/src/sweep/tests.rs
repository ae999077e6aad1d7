//! The fit, the −3 dB interpolation, a real batch sweep and the Bode figure.

use std::f64::consts::TAU;

use super::*;
use crate::plot::tests::{png_size, temp_dir};

fn sampled(freq_hz: f64, cycles: f64, f: impl Fn(f64) -> f64) -> (Vec<f64>, Vec<f64>) {
    let n = (cycles / freq_hz * 500.0).round() as usize;
    let t: Vec<f64> = (0..=n).map(|k| 3.0 + k as f64 * 0.002).collect();
    let y = t.iter().map(|&t| f(t)).collect();
    (t, y)
}

#[test]
fn fit_recovers_a_synthetic_sine_exactly() {
    let (a, phi, c) = (17.25, -1.1, 40.0);
    let f = 0.2;
    let (t, y) = sampled(f, 3.0, |t| c + a * (TAU * f * t + phi).sin());
    let (fa, fp, fc) = fit_fundamental(&t, &y, f);
    assert!((fa - a).abs() < 1e-9, "amplitude {fa}");
    assert!((fp - phi).abs() < 1e-9, "phase {fp}");
    assert!((fc - c).abs() < 1e-9, "offset {fc}");
    // the planner's form: mid − amp·cos(ωt) = mid + amp·sin(ωt − π/2)
    let (t, y) = sampled(0.1, 2.5, |t| 40.0 - 30.0 * (TAU * 0.1 * t).cos());
    let (fa, fp, fc) = fit_fundamental(&t, &y, 0.1);
    assert!((fa - 30.0).abs() < 1e-9 && (fc - 40.0).abs() < 1e-9);
    assert!(
        (fp + std::f64::consts::FRAC_PI_2).abs() < 1e-9,
        "phase {fp}"
    );
}

#[test]
fn fit_under_encoder_quantisation_and_harmonics() {
    let q = 360.0 / 4096.0; // one AMT203 count, deg
    let f = 0.25;
    let (t, y) = sampled(f, 3.0, |t| {
        let v = 40.0 + 29.0 * (TAU * f * t - 0.7).sin() + 2.0 * (3.0 * TAU * f * t).sin();
        (v / q).round() * q
    });
    let (fa, fp, fc) = fit_fundamental(&t, &y, f);
    assert!((fa - 29.0).abs() < 2e-3, "amplitude {fa}");
    assert!((fp + 0.7).abs() < 1e-4, "phase {fp}");
    assert!((fc - 40.0).abs() < 2e-3, "offset {fc}");
}

#[test]
fn fit_of_nothing_is_nan_not_a_panic() {
    let (a, p, c) = fit_fundamental(&[], &[], 0.1);
    assert!(a.is_nan() && p.is_nan() && c.is_nan());
    let (a, ..) = fit_fundamental(&[0.0, 1.0, 2.0], &[f64::NAN; 3], 0.1);
    assert!(a.is_nan());
    let (a, ..) = fit_fundamental(&[1.0; 10], &[2.0; 10], 0.1);
    assert!(a.is_nan(), "one time stamp is degenerate");
    assert!(
        fit_fundamental(&[0.0, 1.0, 2.0], &[1.0, 2.0, 3.0], 0.0)
            .0
            .is_nan()
    );
}

fn point(freq_hz: f64, gain_db: f64) -> SweepPoint {
    SweepPoint {
        freq_hz,
        gain_db,
        phase_deg: 0.0,
        max_abs_error_deg: 0.0,
        saturated_fraction: 0.0,
    }
}

#[test]
fn minus_3db_is_interpolated_in_log_frequency() {
    let pts = [
        point(0.1, -0.5),
        point(0.2, -2.0),
        point(0.4, -5.0),
        point(0.8, -2.0),
    ];
    // between 0.2 (−2 dB) and 0.4 (−5 dB): a third of the way in log f
    let expect = (0.2f64.ln() + (0.4f64.ln() - 0.2f64.ln()) / 3.0).exp();
    let f = minus_3db_hz(&pts).unwrap_or(f64::NAN);
    assert!((f - expect).abs() < 1e-12, "{f} vs {expect}");
    assert_eq!(minus_3db_hz(&[point(0.1, -0.1), point(0.2, -1.0)]), None);
    assert_eq!(minus_3db_hz(&[point(0.1, -4.0), point(0.2, -6.0)]), None);
    assert_eq!(minus_3db_hz(&[]), None);
    let exact = minus_3db_hz(&[point(0.1, -1.0), point(0.3, -3.0)]).unwrap_or(f64::NAN);
    assert!(
        (exact - 0.3).abs() < 1e-12,
        "a point at exactly -3 dB: {exact}"
    );
}

#[test]
fn phases_unwrap_along_frequency() {
    let mut pts: Vec<SweepPoint> = [-100.0, -170.0, 170.0, 150.0]
        .iter()
        .enumerate()
        .map(|(i, &p)| SweepPoint {
            phase_deg: p,
            ..point(0.1 * (i + 1) as f64, 0.0)
        })
        .collect();
    fit::unwrap_phases(&mut pts);
    let got: Vec<f64> = pts.iter().map(|p| p.phase_deg).collect();
    assert_eq!(got, vec![-100.0, -170.0, -190.0, -210.0]);
}

#[test]
fn analyze_rejects_short_and_empty_runs() {
    assert!(matches!(
        analyze(&[], 0.1, 0.0),
        Err(SweepError::TooShort { .. })
    ));
    let rows: Vec<Row> = (0..=1000)
        .map(|k| Row {
            t_s: k as f64 * 0.002,
            ref_knee_deg: f64::NAN,
            knee_deg: 1.0,
            ..Row::default()
        })
        .collect();
    assert!(matches!(
        analyze(&rows, 0.5, 0.0),
        Err(SweepError::NoFit { .. })
    ));
    let e = analyze(&rows, 0.1, 0.0)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("--cycles"), "{e}");
}

#[test]
fn profile_for_keeps_the_band_and_sets_the_windows() {
    let base = Profile::load(None, &["controller.kind=pid".into()]).expect("default profile");
    let p = profile_for(&base, 0.25, 3, 1);
    assert_eq!(p.planner.kind, TrajectoryKind::Sine);
    assert_eq!(
        (p.planner.min_knee_deg, p.planner.max_knee_deg),
        (10.0, 70.0)
    );
    assert!((p.run.duration_s - 16.0).abs() < 1e-12);
    assert!((p.run.settle_s - 4.0).abs() < 1e-12);
    assert_eq!(p.controller.kind, ControllerKind::Pid);
    assert!(p.validate().is_ok());
}

#[test]
fn sweep_args_defaults_match_the_command_line() {
    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        sweep: SweepArgs,
    }
    let cli = <Cli as clap::Parser>::try_parse_from(["sweep"]).expect("parse");
    assert_eq!(cli.sweep, SweepArgs::default());
    let cli = <Cli as clap::Parser>::try_parse_from([
        "sweep",
        "--controller",
        "pid",
        "--freqs",
        "0.1,0.3",
        "--check-lockstep",
        "0.1",
    ])
    .expect("parse");
    assert_eq!(cli.sweep.controller, Some(SweepController::Pid));
    assert_eq!(cli.sweep.freqs, vec![0.1, 0.3]);
    assert_eq!(cli.sweep.check_lockstep, vec![0.1]);
}

#[test]
fn bad_sweep_arguments_are_errors() {
    let base = Profile::load(None, &[]).expect("default profile");
    let bad = |args: SweepArgs| run_sweep(&base, &args, None).err().map(|e| e.to_string());
    let e = bad(SweepArgs {
        freqs: vec![0.0],
        ..SweepArgs::default()
    })
    .unwrap_or_default();
    assert!(e.contains("--freqs 0"), "{e}");
    let e = bad(SweepArgs {
        freqs: vec![],
        ..SweepArgs::default()
    })
    .unwrap_or_default();
    assert!(e.contains("no frequencies"), "{e}");
    let e = bad(SweepArgs {
        cycles: 0,
        ..SweepArgs::default()
    })
    .unwrap_or_default();
    assert!(e.contains("--cycles"), "{e}");
    let e = bad(SweepArgs {
        freqs: vec![2.0],
        cycles: 1,
        check_lockstep: vec![2.0],
        ..SweepArgs::default()
    })
    .unwrap_or_default();
    assert!(e.contains("lockstep runner"), "{e}");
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
    let batch: Runner = &crate::batch::run_batch;
    let report = run_sweep(&base, &args, Some(batch)).expect("sweep");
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

    let dir = temp_dir("sweep-bode");
    let png = dir.join("bode.png");
    render_bode_png(&report, &png, "test sweep").expect("bode");
    assert_eq!(png_size(&png), Some(bode::BODE_SIZE_PX));
    let csv = dir.join("sweep.csv");
    report.write_csv(&csv).expect("csv");
    let text = std::fs::read_to_string(&csv).expect("read csv");
    assert_eq!(text.lines().count(), 4);
    assert!(text.starts_with("freq_hz,gain_db,phase_deg"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bode_of_nothing_is_an_error_and_nan_points_are_skipped() {
    let dir = temp_dir("sweep-bode-empty");
    let png = dir.join("bode.png");
    let mut report = SweepReport {
        points: vec![],
        minus_3db_hz: None,
        checks: vec![],
        wall_s: 0.0,
    };
    let e = render_bode_png(&report, &png, "empty").err();
    assert!(
        matches!(e, Some(crate::plot::PlotError::NoData(_))),
        "{e:?}"
    );
    report.points = vec![point(0.1, f64::NAN), point(0.2, -1.0)];
    render_bode_png(&report, &png, "one point").expect("one finite point draws");
    assert_eq!(png_size(&png), Some(bode::BODE_SIZE_PX));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The measurement of the task: the default sweep for smc and pid in a release build,
/// `cargo test --release -p polyknee --lib sweep -- --ignored --nocapture`.
#[test]
#[ignore = "minutes in a debug build; run with --release"]
fn default_sweep_smc_and_pid() {
    let base = Profile::load(None, &[]).expect("default profile");
    for c in [SweepController::Smc, SweepController::Pid] {
        let args = SweepArgs {
            controller: Some(c),
            ..SweepArgs::default()
        };
        let report = run_sweep(&base, &args, None).expect("sweep");
        println!("controller {c:?}\n{}", report.table());
        let png = std::env::temp_dir().join(format!("polyknee-bode-{c:?}.png").to_lowercase());
        render_bode_png(&report, &png, &format!("default sweep, {c:?}")).expect("bode");
        println!("  figure {}", png.display());
    }
}
