//! The fit, the −3 dB interpolation, a sweep over a synthetic first-order runner and the Bode
//! figure. The sweep over the real batch runner is in the supervisor's tests
//! (`cli/tests/tools.rs`).

use std::f64::consts::TAU;

use polyknee_plot::png_size;

use super::*;

/// A fresh temp directory for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("polyknee-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create a temp dir");
    d
}

/// Corner frequency of [`first_order`], Hz.
const CORNER_HZ: f64 = 0.2;

/// A stand-in runner: the knee follows the profile's sine reference through a first-order lag
/// with its corner at [`CORNER_HZ`] (gain 1/√(1 + (f/fc)²), phase −atan(f/fc)), sampled at the
/// profile's rate over its duration; saturated above the corner.
fn first_order(p: &Profile) -> Result<Vec<Row>, RunnerError> {
    let f = p.planner.freq_hz;
    let mid = (p.planner.min_knee_deg + p.planner.max_knee_deg) / 2.0;
    let amp = (p.planner.max_knee_deg - p.planner.min_knee_deg) / 2.0;
    let gain = 1.0 / (1.0 + (f / CORNER_HZ).powi(2)).sqrt();
    let lag = (f / CORNER_HZ).atan();
    let n = (p.run.duration_s * p.run.rate_hz as f64).round() as usize;
    Ok((0..=n)
        .map(|k| {
            let t = k as f64 * p.run.period_s();
            let r = mid - amp * (TAU * f * t).cos();
            let y = mid - gain * amp * (TAU * f * t - lag).cos();
            Row {
                t_s: t,
                ref_knee_deg: r,
                knee_deg: y,
                error_deg: y - r,
                saturated: u32::from(f > CORNER_HZ),
                ..Row::default()
            }
        })
        .collect())
}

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
    let bad = |args: SweepArgs| {
        run_sweep(&base, &args, &first_order, None)
            .err()
            .map(|e| e.to_string())
    };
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

/// A sweep over the first-order stand-in: ascending points, the gain and phase of the lag,
/// the −3 dB crossing between the points around the corner, the lockstep check with the same
/// runner identical, and the outputs written.
#[test]
fn sweep_of_a_first_order_lag_finds_its_corner() {
    let base = Profile::load(None, &[]).expect("default profile");
    let args = SweepArgs {
        freqs: vec![0.6, 0.1, 0.3],
        cycles: 1,
        settle_cycles: 1,
        check_lockstep: vec![0.3],
        ..SweepArgs::default()
    };
    let report = run_sweep(&base, &args, &first_order, Some(&first_order)).expect("sweep");
    let f: Vec<f64> = report.points.iter().map(|p| p.freq_hz).collect();
    assert_eq!(f, vec![0.1, 0.3, 0.6], "ascending");
    for p in &report.points {
        let x = p.freq_hz / CORNER_HZ;
        let gain_db = -10.0 * (1.0 + x * x).log10();
        assert!((p.gain_db - gain_db).abs() < 1e-6, "{p:?} vs {gain_db} dB");
        assert!((p.phase_deg + x.atan().to_degrees()).abs() < 1e-6, "{p:?}");
    }
    let f3 = report.minus_3db_hz.unwrap_or(f64::NAN);
    assert!(f3 > 0.1 && f3 < 0.3, "{f3}");
    assert_eq!(report.points[0].saturated_fraction, 0.0);
    assert_eq!(report.points[2].saturated_fraction, 1.0);
    assert_eq!(report.checks.len(), 1);
    let (cf, b, l) = report.checks[0];
    assert_eq!((cf, b), (0.3, report.points[1].gain_db));
    assert_eq!(b, l, "the same runner gives the same gain");
    assert!(report.table().contains("identical"), "{}", report.table());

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
fn a_failing_runner_names_the_frequency() {
    let base = Profile::load(None, &[]).expect("default profile");
    let args = SweepArgs {
        freqs: vec![0.25],
        cycles: 1,
        ..SweepArgs::default()
    };
    let fail = |_: &Profile| -> Result<Vec<Row>, RunnerError> { Err("no cores today".into()) };
    let e = run_sweep(&base, &args, &fail, None).err();
    assert!(
        matches!(&e, Some(SweepError::Run { freq_hz, reason }) if *freq_hz == 0.25 && reason == "no cores today"),
        "{e:?}"
    );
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
        matches!(e, Some(polyknee_plot::PlotError::NoData(_))),
        "{e:?}"
    );
    report.points = vec![point(0.1, f64::NAN), point(0.2, -1.0)];
    render_bode_png(&report, &png, "one point").expect("one finite point draws");
    assert_eq!(png_size(&png), Some(bode::BODE_SIZE_PX));
    let _ = std::fs::remove_dir_all(&dir);
}
