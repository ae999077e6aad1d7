//! # polyknee-plot
//!
//! `polyknee plot`: one PNG of a run with four stacked panels on a shared time axis, like the
//! paper's Fig. 12 — (a) reference and measured knee angle, (b) tracking error, (c) motor speed
//! and command with the ±speed limit, (d) chamber pressures.
//!
//! Text is drawn with a TTF found at run time (`POLYKNEE_FONT`, else DejaVu Sans and a few usual
//! paths; plotters' `ab_glyph` backend). NaN samples are skipped; a panel with nothing finite
//! shows a note. Long runs are decimated to the minimum and maximum of each pixel column.
//!
//! Where to start: [`PlotData::from_rows`] → [`render_png`]; the command is [`plot_main`]. The
//! rows come from `polyknee-runlog` (CSV here, a recording through the caller's [`RowReader`]);
//! [`with_png`], [`header`] and [`font`] are the pieces `polyknee-sweep` draws its Bode plot with.
#![warn(missing_docs)]

pub mod bars;
mod command;
pub mod csv;
mod decimate;
pub mod font;
mod panels;

#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use plotters::prelude::*;

pub use command::{PlotArgs, RowReader, load_profile, plot_main};
pub use csv::{CsvError, read_rows};

use panels::{HLine, Line, Panel, de, draw_panel};
use polyknee_common::profile::Profile;
use polyknee_runlog::Row;

/// Default figure width, px.
pub const DEFAULT_WIDTH_PX: u32 = 1600;
/// Default figure height, px.
pub const DEFAULT_HEIGHT_PX: u32 = 1200;
/// Accepted figure sizes, px (each side).
pub const SIZE_RANGE_PX: std::ops::RangeInclusive<u32> = 200..=10_000;
/// Height of the title block, px.
const HEADER_PX: u32 = 80;

/// Why a figure was not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// No usable font file (message names the fix).
    #[error("plot: {0}")]
    Font(#[from] font::FontError),
    /// Nothing to draw (no rows, no finite time stamps, no finite sweep point).
    #[error("plot: nothing to draw: {0}")]
    NoData(String),
    /// A requested size outside [`SIZE_RANGE_PX`].
    #[error(
        "plot: {width_px}x{height_px} px is outside {}..={} px per side; pick a size in that range",
        SIZE_RANGE_PX.start(),
        SIZE_RANGE_PX.end()
    )]
    Size {
        /// Width asked for, px.
        width_px: u32,
        /// Height asked for, px.
        height_px: u32,
    },
    /// The output path is not a `.png` file.
    #[error(
        "plot: {}: the figure is written as PNG; give a file name ending in .png",
        .0.display()
    )]
    Path(PathBuf),
    /// plotters failed to draw or to write the file.
    #[error(
        "plot: {}: {reason}; check that the directory exists and is writable",
        path.display()
    )]
    Draw {
        /// The output.
        path: PathBuf,
        /// plotters' message.
        reason: DrawError,
    },
    /// The input CSV could not be read.
    #[error("plot: cannot read {}: {source}", path.display())]
    ReadCsv {
        /// The input.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The input CSV is not one `polyknee run --csv FILE` writes.
    #[error("plot: {}: {source}", path.display())]
    Csv {
        /// The input.
        path: PathBuf,
        /// What is wrong with it.
        source: CsvError,
    },
    /// The input is not a `.csv` and the command has no reader for other files.
    #[error(
        "plot: {}: not a .csv; give a file written by `polyknee run --csv FILE`",
        .0.display()
    )]
    NotCsv(PathBuf),
    /// The reader of other files (an MCAP recording) failed; its message as it gave it.
    #[error("{0}")]
    Reader(Box<dyn std::error::Error + Send + Sync>),
    /// The profile (`--profile`, `--set`) did not load.
    #[error(transparent)]
    Profile(#[from] polyknee_common::profile::ProfileError),
}

/// A drawing step of plotters failed (its message).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DrawError(pub String);

/// The signals of one figure, one value per control period (NaN where not recorded).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlotData {
    /// Title (profile and controller).
    pub title: String,
    /// Second line (reference, rate, error figures).
    pub subtitle: String,
    /// Time, s.
    pub t_s: Vec<f64>,
    /// Reference knee angle, deg.
    pub ref_knee_deg: Vec<f64>,
    /// Measured knee angle, deg.
    pub knee_deg: Vec<f64>,
    /// Tracking error measured − reference, deg.
    pub error_deg: Vec<f64>,
    /// Motor speed, rpm.
    pub motor_rpm: Vec<f64>,
    /// Speed command, rpm.
    pub cmd_rpm: Vec<f64>,
    /// Motor speed limit drawn as ±dashed lines, rpm (not drawn unless finite and > 0).
    pub motor_limit_rpm: f64,
    /// Cap-side pressure, bar.
    pub p1_bar: Vec<f64>,
    /// Rod-side pressure, bar.
    pub p2_bar: Vec<f64>,
}

impl PlotData {
    /// The figure data of `rows`.
    pub fn from_rows(
        title: impl Into<String>,
        subtitle: impl Into<String>,
        rows: &[Row],
        motor_limit_rpm: f64,
    ) -> Self {
        let col = |f: fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
        Self {
            title: title.into(),
            subtitle: subtitle.into(),
            t_s: col(|r| r.t_s),
            ref_knee_deg: col(|r| r.ref_knee_deg),
            knee_deg: col(|r| r.knee_deg),
            error_deg: col(|r| r.error_deg),
            motor_rpm: col(|r| r.motor_rpm),
            cmd_rpm: col(|r| r.cmd_rpm),
            motor_limit_rpm,
            p1_bar: col(|r| r.p1_bar),
            p2_bar: col(|r| r.p2_bar),
        }
    }
}

/// Title and subtitle of a run of `profile`: profile and controller; reference, rate, duration
/// and the error figures over t ≥ `run.settle_s`.
pub fn titles(profile: &Profile, rows: &[Row]) -> (String, String) {
    let summary =
        polyknee_runlog::Summary::new(profile, rows, polyknee_runlog::RunFacts::default());
    let p = &profile.planner;
    let kind = format!("{:?}", p.kind).to_lowercase();
    let reference = match p.kind {
        polyknee_common::trajectory::TrajectoryKind::Sine => {
            format!("sine {} Hz", p.freq_hz)
        }
        _ => kind,
    };
    let title = format!(
        "polyknee: profile {}, controller {}",
        summary.profile, summary.controller
    );
    let subtitle = format!(
        "{reference}, {}\u{2013}{} deg, {} Hz, {:.1} s; max |error| {:.3} deg, rms {:.3} deg (t \u{2265} {} s); saturated {:.1} %",
        p.min_knee_deg,
        p.max_knee_deg,
        summary.rate_hz,
        summary.duration_s,
        summary.max_abs_error_deg,
        summary.rms_error_deg,
        summary.error_window_start_s,
        summary.saturated_fraction * 100.0
    );
    (title, subtitle)
}

/// The motor speed limit the controller works against, rpm (drive limit and command limit).
pub fn motor_limit_rpm(profile: &Profile) -> f64 {
    profile
        .motor
        .max_speed_rpm
        .min(profile.safety.max_command_rpm)
}

/// Checks the size and the file name of a figure.
pub fn check_output(path: &Path, width_px: u32, height_px: u32) -> Result<(), PlotError> {
    if !SIZE_RANGE_PX.contains(&width_px) || !SIZE_RANGE_PX.contains(&height_px) {
        return Err(PlotError::Size {
            width_px,
            height_px,
        });
    }
    let png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !png {
        return Err(PlotError::Path(path.to_path_buf()));
    }
    Ok(())
}

/// Draws with `draw` on a `width_px`×`height_px` PNG at `path`; a failed figure leaves no file.
/// Sizes in px; the font is registered first (see [`font`]).
pub fn with_png(
    path: &Path,
    width_px: u32,
    height_px: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<(), DrawError>,
) -> Result<(), PlotError> {
    check_output(path, width_px, height_px)?;
    font::ensure_font()?;
    let result = {
        let root = BitMapBackend::new(path, (width_px, height_px)).into_drawing_area();
        root.fill(&WHITE)
            .map_err(de)
            .and_then(|_| draw(&root))
            .and_then(|_| root.present().map_err(de))
    }; // the backend is dropped (and may write what it has) here
    result.map_err(|reason| {
        let _ = std::fs::remove_file(path);
        PlotError::Draw {
            path: path.to_path_buf(),
            reason,
        }
    })
}

/// Draws a title and a subtitle in the top 80 px of `root`; returns the rest.
pub fn header<'a>(
    root: &DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>,
    title: &str,
    subtitle: &str,
) -> Result<DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>, DrawError> {
    let (head, body) = root.split_vertically(HEADER_PX);
    head.draw_text(
        title,
        &TextStyle::from((font::FAMILY, 28).into_font()).color(&BLACK),
        (20, 12),
    )
    .map_err(de)?;
    head.draw_text(
        subtitle,
        &TextStyle::from((font::FAMILY, 18).into_font()).color(&RGBColor(80, 80, 80)),
        (20, 48),
    )
    .map_err(de)?;
    Ok(body)
}

/// Writes the four-panel figure of `data` to `path` (a `.png`), `width_px`×`height_px`
/// (default [`DEFAULT_WIDTH_PX`]×[`DEFAULT_HEIGHT_PX`]).
pub fn render_png(
    data: &PlotData,
    path: &Path,
    width_px: u32,
    height_px: u32,
) -> Result<(), PlotError> {
    check_output(path, width_px, height_px)?;
    let Some((t0, t1)) = decimate::finite_range(data.t_s.iter().copied()) else {
        return Err(PlotError::NoData(format!(
            "{}: no rows with a finite time; record a run first (`polyknee run --csv FILE`)",
            path.display()
        )));
    };
    let t1 = if t1 > t0 { t1 } else { t0 + 1.0 };
    let limit = data.motor_limit_rpm;
    let limit_label = format!("\u{b1}{limit:.0} rpm limit");
    let limits = if limit.is_finite() && limit > 0.0 {
        vec![
            HLine {
                label: Some(&limit_label),
                y: limit,
                color: RGBColor(200, 30, 30),
            },
            HLine {
                label: None,
                y: -limit,
                color: RGBColor(200, 30, 30),
            },
        ]
    } else {
        Vec::new()
    };
    let panels = [
        Panel {
            caption: "(a) knee angle",
            y_desc: "knee angle (deg)",
            lines: vec![
                line(
                    "measured (encoder)",
                    &data.knee_deg,
                    RGBColor(215, 40, 40),
                    3,
                ),
                line("reference", &data.ref_knee_deg, RGBColor(0, 0, 0), 1),
            ],
            hlines: Vec::new(),
            empty_note: "no knee-angle samples",
        },
        Panel {
            caption: "(b) tracking error (measured \u{2212} reference)",
            y_desc: "error (deg)",
            lines: vec![line("error", &data.error_deg, RGBColor(215, 40, 40), 1)],
            hlines: vec![HLine {
                label: None,
                y: 0.0,
                color: RGBColor(150, 150, 150),
            }],
            empty_note: "no error samples",
        },
        Panel {
            caption: "(c) motor speed",
            y_desc: "speed (rpm)",
            lines: vec![
                line("motor", &data.motor_rpm, RGBColor(30, 90, 200), 2),
                line("command", &data.cmd_rpm, RGBColor(245, 150, 30), 1),
            ],
            hlines: limits,
            empty_note: "no motor samples",
        },
        Panel {
            caption: "(d) chamber pressures",
            y_desc: "pressure (bar)",
            lines: vec![
                line("p1 (cap side)", &data.p1_bar, RGBColor(30, 90, 200), 1),
                line("p2 (rod side)", &data.p2_bar, RGBColor(30, 150, 60), 1),
            ],
            hlines: Vec::new(),
            empty_note: "no pressure samples (a hardware run has no plant model)",
        },
    ];
    with_png(path, width_px, height_px, |root| {
        let body = header(root, &data.title, &data.subtitle)?;
        let areas = body.split_evenly((panels.len(), 1));
        for (i, (area, panel)) in areas.iter().zip(&panels).enumerate() {
            let last = i + 1 == panels.len();
            draw_panel(area, panel, &data.t_s, (t0, t1), last.then_some("time (s)"))?;
        }
        Ok(())
    })
}

/// Width and height of the PNG file at `path`, px, from its IHDR chunk after checking the
/// signature; `None` when it is not a PNG (a check for the tools' tests and scripts).
pub fn png_size(path: &Path) -> Option<(u32, u32)> {
    let b = std::fs::read(path).ok()?;
    let sig = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    if b.len() < 24 || b[..8] != sig || &b[12..16] != b"IHDR" {
        return None;
    }
    let be = |s: &[u8]| u32::from_be_bytes([s[0], s[1], s[2], s[3]]);
    Some((be(&b[16..20]), be(&b[20..24])))
}

fn line<'a>(label: &'a str, y: &'a [f64], color: RGBColor, width_px: u32) -> Line<'a> {
    Line {
        label,
        y,
        color,
        width_px,
    }
}
