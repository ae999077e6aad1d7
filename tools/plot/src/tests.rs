//! Figures: valid PNGs of the requested size, NaN and empty input, the command on a CSV. A real
//! batch run drawn is in the supervisor's tests (`cli/tests/tools.rs`).

use super::*;

/// A fresh temp directory for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("polyknee-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create a temp dir");
    d
}

fn synthetic_rows(n: usize) -> Vec<Row> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.002;
            let r = 40.0 - 30.0 * (std::f64::consts::TAU * 0.1 * t).cos();
            Row {
                t_s: t,
                ref_knee_deg: r,
                knee_deg: r + 0.3 * (t * 3.0).sin(),
                error_deg: 0.3 * (t * 3.0).sin(),
                motor_rpm: 4000.0 * (std::f64::consts::TAU * 0.1 * t).sin(),
                cmd_rpm: 4100.0 * (std::f64::consts::TAU * 0.1 * t).sin(),
                p1_bar: 5.0 + (t * 0.5).sin(),
                p2_bar: 3.0,
                ..Row::default()
            }
        })
        .collect()
}

#[test]
fn render_png_writes_a_png_of_the_requested_size() {
    let dir = temp_dir("plot-size");
    let rows = synthetic_rows(5000);
    let data = PlotData::from_rows("title", "subtitle", &rows, 5000.0);
    let path = dir.join("a.png");
    render_png(&data, &path, DEFAULT_WIDTH_PX, DEFAULT_HEIGHT_PX).expect("render");
    assert_eq!(png_size(&path), Some((1600, 1200)));
    let small = dir.join("b.png");
    render_png(&data, &small, 640, 480).expect("render small");
    assert_eq!(png_size(&small), Some((640, 480)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_pressures_leave_a_note_not_a_panic() {
    let dir = temp_dir("plot-nan");
    let mut rows = synthetic_rows(2000);
    for r in &mut rows {
        r.p1_bar = f64::NAN;
        r.p2_bar = f64::NAN;
        r.motor_rpm = f64::NAN;
    }
    rows[7].knee_deg = f64::NAN;
    rows[9].t_s = f64::NAN;
    let data = PlotData::from_rows("hardware run", "no plant", &rows, f64::NAN);
    let path = dir.join("nan.png");
    render_png(&data, &path, 800, 600).expect("NaN series are skipped");
    assert_eq!(png_size(&path), Some((800, 600)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn empty_or_bad_input_is_an_error() {
    let dir = temp_dir("plot-empty");
    let path = dir.join("empty.png");
    let empty = PlotData::from_rows("t", "s", &[], 5000.0);
    let e = render_png(&empty, &path, 800, 600).err();
    assert!(matches!(e, Some(PlotError::NoData(_))), "{e:?}");
    assert!(!path.exists());
    let data = PlotData::from_rows("t", "s", &synthetic_rows(10), 5000.0);
    let e = render_png(&data, &dir.join("x.jpg"), 800, 600).err();
    assert!(matches!(e, Some(PlotError::Path(_))), "{e:?}");
    let e = render_png(&data, &path, 10, 600).err();
    assert!(matches!(e, Some(PlotError::Size { .. })), "{e:?}");
    let e = render_png(&data, &dir.join("no/such/dir/x.png"), 800, 600)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("no/such/dir/x.png"), "{e}");
    let one = PlotData::from_rows("t", "s", &synthetic_rows(1), 5000.0);
    render_png(&one, &path, 800, 600).expect("a single row still draws");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plot_main_draws_a_csv_and_refuses_other_files_without_a_reader() {
    let dir = temp_dir("plot-main");
    let profile = Profile::load(None, &["run.duration_s=4".into()]).expect("default profile");
    let rows = synthetic_rows(2000);
    let csv = dir.join("run.csv");
    polyknee_runlog::write_csv(&csv, &rows).expect("write csv");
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
    let mcap = PlotArgs {
        input: dir.join("run.mcap"),
        ..args.clone()
    };
    let e = plot_main(&mcap, None).err();
    assert!(
        matches!(&e, Some(PlotError::NotCsv(p)) if p.ends_with("run.mcap")),
        "{e:?}"
    );
    assert!(
        e.map(|e| e.to_string())
            .unwrap_or_default()
            .contains("run.mcap")
    );
    // a reader's error comes back as it gave it
    let refuse = |_: &Path| -> Result<Vec<Row>, Box<dyn std::error::Error + Send + Sync>> {
        Err("not a recording".into())
    };
    let e = plot_main(&mcap, Some(&refuse)).err().map(|e| e.to_string());
    assert_eq!(e.as_deref(), Some("not a recording"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn png_size_checks_the_signature() {
    let dir = temp_dir("plot-png-size");
    let p = dir.join("x.png");
    std::fs::write(&p, b"not a png at all, not even close").expect("write");
    assert_eq!(png_size(&p), None);
    assert_eq!(png_size(&dir.join("missing.png")), None);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Draws 10 minutes at 1 kHz (decimated) for a look:
/// `cargo test -p polyknee-plot -- --ignored --nocapture demo`.
#[test]
#[ignore = "writes a figure to the temp dir for a look"]
fn demo_figure_of_a_long_run() {
    let rows: Vec<Row> = synthetic_rows(600_001)
        .into_iter()
        .map(|r| Row {
            t_s: r.t_s / 2.0,
            ..r
        })
        .collect();
    let data = PlotData::from_rows("10 min at 1 kHz", "synthetic", &rows, 5000.0);
    let path = std::env::temp_dir().join("polyknee-demo-long.png");
    let t0 = std::time::Instant::now();
    render_png(&data, &path, DEFAULT_WIDTH_PX, DEFAULT_HEIGHT_PX).expect("render");
    println!(
        "{} ({} rows) in {:.3} s",
        path.display(),
        rows.len(),
        t0.elapsed().as_secs_f64()
    );
}
