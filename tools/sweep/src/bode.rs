//! The Bode plot of a sweep, like the paper's Fig. 13: (a) magnitude in dB and (b) phase in deg
//! over log frequency, a dashed −3 dB line and a marker at the −3 dB frequency.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::SweepReport;
use polyknee_plot::font::FAMILY;
use polyknee_plot::{DrawError, PlotError, header, with_png};

/// Size of the Bode figure, px.
pub const BODE_SIZE_PX: (u32, u32) = (1200, 900);

const MARK: RGBColor = RGBColor(200, 30, 30);
const CURVE: RGBColor = RGBColor(30, 90, 200);

/// One of the two panels.
struct BodePanel<'a> {
    caption: &'a str,
    y_desc: &'a str,
    pts: Vec<(f64, f64)>,
    /// Dashed horizontal line (the −3 dB level).
    level: Option<(f64, &'a str)>,
    /// The −3 dB frequency and the curve's value there.
    marker: Option<(f64, f64)>,
    x_desc: Option<&'a str>,
}

/// Writes the Bode plot of `report` to `path` (a `.png`, [`BODE_SIZE_PX`]).
pub fn render_bode_png(report: &SweepReport, path: &Path, title: &str) -> Result<(), PlotError> {
    let pts: Vec<_> = report
        .points
        .iter()
        .filter(|p| p.freq_hz.is_finite() && p.freq_hz > 0.0 && p.gain_db.is_finite())
        .collect();
    if pts.is_empty() {
        return Err(PlotError::NoData(format!(
            "{}: the sweep has no point with a finite gain; run `polyknee sweep` with --freqs",
            path.display()
        )));
    }
    let fmin = pts.iter().map(|p| p.freq_hz).fold(f64::INFINITY, f64::min);
    let fmax = pts.iter().map(|p| p.freq_hz).fold(0.0, f64::max);
    let x_range = (fmin / 1.25, fmax * 1.25);
    let gain: Vec<(f64, f64)> = pts.iter().map(|p| (p.freq_hz, p.gain_db)).collect();
    let phase: Vec<(f64, f64)> = pts
        .iter()
        .filter(|p| p.phase_deg.is_finite())
        .map(|p| (p.freq_hz, p.phase_deg))
        .collect();
    let f3 = report.minus_3db_hz.filter(|f| f.is_finite() && *f > 0.0);
    let phase_at_f3 = f3.and_then(|f| interp_log(&phase, f));
    let subtitle = match f3 {
        Some(f) => format!(
            "\u{2212}3 dB at {f:.3} Hz (paper \u{a7}5: about 0.21 Hz); {} points, wall {:.1} s",
            pts.len(),
            report.wall_s
        ),
        None => format!(
            "no \u{2212}3 dB crossing in {fmin}\u{2013}{fmax} Hz; {} points, wall {:.1} s",
            pts.len(),
            report.wall_s
        ),
    };
    let level_label = "\u{2212}3 dB".to_string();
    let marker_label = f3.map(|f| format!("{f:.3} Hz"));
    let panels = [
        BodePanel {
            caption: "(a) magnitude: measured / reference knee angle",
            y_desc: "magnitude (dB)",
            pts: gain,
            level: Some((-3.0, &level_label)),
            marker: f3.map(|f| (f, -3.0)),
            x_desc: None,
        },
        BodePanel {
            caption: "(b) phase",
            y_desc: "phase (deg)",
            pts: phase,
            level: None,
            marker: f3.zip(phase_at_f3),
            x_desc: Some("frequency (Hz, log scale)"),
        },
    ];
    let (w, h) = BODE_SIZE_PX;
    with_png(path, w, h, |root| {
        let body = header(root, title, &subtitle)?;
        let areas = body.split_evenly((2, 1));
        for (area, panel) in areas.iter().zip(&panels) {
            draw(area, panel, x_range, marker_label.as_deref())?;
        }
        Ok(())
    })
}

/// Linear interpolation of `pts` (sorted by x) at `x` in log x.
fn interp_log(pts: &[(f64, f64)], x: f64) -> Option<f64> {
    pts.windows(2).find_map(|w| {
        let ((xa, ya), (xb, yb)) = (w[0], w[1]);
        (xa <= x && x <= xb && xb > xa).then(|| {
            let frac = (x.ln() - xa.ln()) / (xb.ln() - xa.ln());
            ya + frac * (yb - ya)
        })
    })
}

/// The y range of `p`: its points and level line, at least -1..1, padded by 8 % each side.
fn y_range(p: &BodePanel) -> (f64, f64) {
    let ys = p.pts.iter().map(|q| q.1).chain(p.level.map(|l| l.0));
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
        (lo.min(y), hi.max(y))
    });
    let (lo, hi) = if lo.is_finite() {
        (lo.min(-1.0), hi.max(1.0))
    } else {
        (-1.0, 1.0)
    };
    let span = hi - lo;
    (lo - 0.08 * span, hi + 0.08 * span)
}

/// The chart of a panel: frequency in Hz (log scale) on x, the panel's unit on y.
type BodeChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<LogCoord<f64>, RangedCoordf64>>;

/// Any drawing error as a [`DrawError`].
fn de<E: std::fmt::Display>(e: E) -> DrawError {
    DrawError(e.to_string())
}

/// Draws panel `p` on `area` over `x0..x1` Hz; `marker_label` is written beside the marker.
fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &BodePanel,
    (x0, x1): (f64, f64),
    marker_label: Option<&str>,
) -> Result<(), DrawError> {
    let y = y_range(p);
    let mut chart = bode_chart(area, p, (x0, x1), y)?;
    if let Some(level) = p.level {
        draw_level(&mut chart, level, (x0, x1))?;
    }
    draw_curve(&mut chart, &p.pts)?;
    if let Some(marker) = p.marker {
        draw_marker(&mut chart, marker, y, marker_label)?;
    }
    draw_legend(&mut chart)
}

/// Height of the x label area, px: room for the axis description when there is one.
fn x_label_px(has_desc: bool) -> u32 {
    if has_desc { 48 } else { 28 }
}

/// Where the marker's label goes for a marker at `(f, y)` (Hz, panel unit) on a panel spanning
/// `ylo..yhi`: a little right of and above it.
fn marker_label_at((f, y): (f64, f64), (ylo, yhi): (f64, f64)) -> (f64, f64) {
    (f * 1.04, y + 0.04 * (yhi - ylo))
}

/// The chart of `p` over `x0..x1` Hz and `ylo..yhi`, with its caption and mesh.
fn bode_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    p: &BodePanel,
    (x0, x1): (f64, f64),
    (ylo, yhi): (f64, f64),
) -> Result<BodeChart<'a, DB>, DrawError> {
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .margin_right(30)
        .caption(p.caption, (FAMILY, 20))
        .x_label_area_size(x_label_px(p.x_desc.is_some()))
        .y_label_area_size(80)
        .build_cartesian_2d((x0..x1).log_scale(), ylo..yhi)
        .map_err(de)?;
    let x_fmt = |v: &f64| format!("{v:.2}");
    let y_fmt = |v: &f64| format!("{v:.0}");
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(p.y_desc)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 17))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205));
    if let Some(d) = p.x_desc {
        mesh.x_desc(d);
    }
    mesh.draw().map_err(de)?;
    Ok(chart)
}

/// The dashed level line `(y, label)` across `x0..x1` Hz, in the legend.
fn draw_level<'a, DB: DrawingBackend + 'a>(
    chart: &mut BodeChart<'a, DB>,
    (y, label): (f64, &str),
    (x0, x1): (f64, f64),
) -> Result<(), DrawError> {
    chart
        .draw_series(DashedLineSeries::new(
            vec![(x0, y), (x1, y)],
            10,
            6,
            stroke(MARK),
        ))
        .map_err(de)?
        .label(label)
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], stroke(MARK)));
    Ok(())
}

/// The measured curve through `pts` (in the legend as `sweep`) and a dot at each point.
fn draw_curve<'a, DB: DrawingBackend + 'a>(
    chart: &mut BodeChart<'a, DB>,
    pts: &[(f64, f64)],
) -> Result<(), DrawError> {
    let curve = stroke(CURVE);
    chart
        .draw_series(LineSeries::new(pts.iter().copied(), curve))
        .map_err(de)?
        .label("sweep")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], curve));
    chart
        .draw_series(pts.iter().map(|&q| Circle::new(q, 5, CURVE.filled())))
        .map_err(de)?;
    Ok(())
}

/// The −3 dB marker at `(f, y)` (Hz, panel unit): a dashed vertical line over `ylo..yhi`, a
/// triangle and, if given, its label.
fn draw_marker<DB: DrawingBackend>(
    chart: &mut BodeChart<'_, DB>,
    (f, y): (f64, f64),
    (ylo, yhi): (f64, f64),
    label: Option<&str>,
) -> Result<(), DrawError> {
    chart
        .draw_series(DashedLineSeries::new(
            vec![(f, ylo), (f, yhi)],
            6,
            6,
            stroke(MARK).stroke_width(1),
        ))
        .map_err(de)?;
    chart
        .draw_series(std::iter::once(TriangleMarker::new(
            (f, y),
            9,
            MARK.filled(),
        )))
        .map_err(de)?;
    if let Some(label) = label {
        chart
            .draw_series(std::iter::once(Text::new(
                label.to_string(),
                marker_label_at((f, y), (ylo, yhi)),
                TextStyle::from((FAMILY, 17).into_font()).color(&MARK),
            )))
            .map_err(de)?;
    }
    Ok(())
}

/// The legend, lower left.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut BodeChart<'a, DB>,
) -> Result<(), DrawError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FAMILY, 15))
        .draw()
        .map_err(de)?;
    Ok(())
}

/// A 2 px stroke of `c` (dashed where a dashed series draws it).
fn stroke(c: RGBColor) -> ShapeStyle {
    ShapeStyle {
        color: c.to_rgba(),
        filled: false,
        stroke_width: 2,
    }
}
