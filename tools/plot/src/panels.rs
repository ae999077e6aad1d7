//! One panel of a stacked figure: line series over the shared time axis, dashed horizontal
//! lines, a legend, or a note when nothing finite is left to draw.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::DrawError;
use super::decimate::{finite_range, min_max};
use super::font::FAMILY;

/// Width of the y label area, px.
const Y_LABEL_PX: u32 = 90;
/// Margin around a panel, px.
const MARGIN_PX: u32 = 10;

/// A series to draw.
pub(crate) struct Line<'a> {
    /// Legend text.
    pub label: &'a str,
    /// Values, one per time stamp (NaN skipped).
    pub y: &'a [f64],
    /// Colour.
    pub color: RGBColor,
    /// Stroke width, px.
    pub width_px: u32,
}

/// A dashed horizontal line (a limit); unlabelled ones stay out of the legend.
pub(crate) struct HLine<'a> {
    /// Legend text.
    pub label: Option<&'a str>,
    /// Value, in the panel's unit.
    pub y: f64,
    /// Colour.
    pub color: RGBColor,
}

/// One panel.
pub(crate) struct Panel<'a> {
    /// Caption above the panel, e.g. `(a) knee angle`.
    pub caption: &'a str,
    /// y axis description with its unit.
    pub y_desc: &'a str,
    /// Series.
    pub lines: Vec<Line<'a>>,
    /// Dashed horizontal lines.
    pub hlines: Vec<HLine<'a>>,
    /// Drawn instead of the series when none has a finite sample.
    pub empty_note: &'a str,
}

/// Any drawing error as a [`DrawError`].
pub(crate) fn de<E: std::fmt::Display>(e: E) -> DrawError {
    DrawError(e.to_string())
}

/// Pads a value range by 6 % each side (±1 when it is a single value).
pub(crate) fn pad((lo, hi): (f64, f64)) -> (f64, f64) {
    let span = hi - lo;
    if span.abs() < 1e-9 {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo - 0.06 * span, hi + 0.06 * span)
    }
}

/// Decimals of the tick labels of an axis spanning `span`: 0 for 60 or 6000, 1 for 3.6, 2 for 0.4.
pub(crate) fn label_decimals(span: f64) -> usize {
    if !span.is_finite() || span <= 0.0 {
        return 2;
    }
    (1.0 - span.log10().floor()).clamp(0.0, 4.0) as usize
}

/// The (t, y) points of one line.
type Points = Vec<(f64, f64)>;

/// The lines of `panel` over `t0..t1` s reduced to `columns` (min/max per column), whether any
/// has a point, and the padded y range (lines and reference lines; 0..1 when empty).
fn panel_points(
    panel: &Panel,
    t: &[f64],
    (t0, t1): (f64, f64),
    columns: usize,
) -> (Vec<Points>, bool, (f64, f64)) {
    let pts: Vec<Points> = panel
        .lines
        .iter()
        .map(|l| min_max(t, l.y, t0, t1, columns))
        .collect();
    let has_data = pts.iter().any(|p| !p.is_empty());
    let values = pts.iter().flatten().map(|p| p.1);
    let range = if has_data {
        finite_range(values.chain(panel.hlines.iter().map(|h| h.y)))
    } else {
        None
    };
    let y = pad(range.unwrap_or((0.0, 1.0)));
    (pts, has_data, y)
}

/// The chart of a panel: time in s on x, the panel's unit on y.
type PanelChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws `panel` on `area` over `t0..t1` s; `x_desc` labels the time axis (bottom panel only).
pub(crate) fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    t: &[f64],
    (t0, t1): (f64, f64),
    x_desc: Option<&str>,
) -> Result<(), DrawError> {
    let (w, _) = area.dim_in_pixel();
    let (pts, has_data, y) = panel_points(panel, t, (t0, t1), plot_columns(w));
    let mut chart = panel_chart(area, panel, (t0, t1), y, x_desc)?;
    if !has_data {
        return draw_note(&mut chart, panel.empty_note, (t0, t1), y);
    }
    draw_hlines(&mut chart, &panel.hlines, (t0, t1))?;
    draw_lines(&mut chart, &panel.lines, pts)?;
    draw_legend(&mut chart)
}

/// Pixel columns of the plot area of a panel `width_px` wide (at least 50): the resolution the
/// lines are reduced to.
fn plot_columns(width_px: u32) -> usize {
    (width_px.saturating_sub(Y_LABEL_PX + 2 * MARGIN_PX) as usize).max(50)
}

/// Height of the x label area, px: room for the axis description when there is one.
fn x_label_px(has_desc: bool) -> u32 {
    if has_desc { 48 } else { 28 }
}

/// The legend text of `line`: its label, marked when it has no point to draw.
fn legend_label(line: &Line, has_points: bool) -> String {
    if has_points {
        line.label.to_string()
    } else {
        format!("{} (no data)", line.label)
    }
}

/// A solid stroke of `color`, `width_px` wide.
fn stroke(color: RGBColor, width_px: u32) -> ShapeStyle {
    ShapeStyle {
        color: color.to_rgba(),
        filled: false,
        stroke_width: width_px,
    }
}

/// The chart of `panel` over `t0..t1` s and `ylo..yhi`, with its caption and mesh.
fn panel_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    panel: &Panel,
    (t0, t1): (f64, f64),
    (ylo, yhi): (f64, f64),
    x_desc: Option<&str>,
) -> Result<PanelChart<'a, DB>, DrawError> {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN_PX)
        .margin_right(3 * MARGIN_PX)
        .caption(panel.caption, (FAMILY, 20))
        .x_label_area_size(x_label_px(x_desc.is_some()))
        .y_label_area_size(Y_LABEL_PX)
        .build_cartesian_2d(t0..t1, ylo..yhi)
        .map_err(de)?;
    let decimals = label_decimals(yhi - ylo);
    let y_fmt = move |v: &f64| format!("{v:.decimals$}");
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(panel.y_desc)
        .y_label_formatter(&y_fmt)
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 17))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205));
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw().map_err(de)?;
    Ok(chart)
}

/// `note` in grey at the centre of the chart over `t0..t1` s and `ylo..yhi`.
fn draw_note<DB: DrawingBackend>(
    chart: &mut PanelChart<'_, DB>,
    note: &str,
    (t0, t1): (f64, f64),
    (ylo, yhi): (f64, f64),
) -> Result<(), DrawError> {
    let style = TextStyle::from((FAMILY, 20).into_font())
        .color(&RGBColor(120, 120, 120))
        .pos(Pos::new(HPos::Center, VPos::Center));
    chart
        .draw_series(std::iter::once(Text::new(
            note.to_string(),
            ((t0 + t1) / 2.0, (ylo + yhi) / 2.0),
            style,
        )))
        .map_err(de)?;
    Ok(())
}

/// The dashed horizontal lines across `t0..t1` s; the labelled ones in the legend.
fn draw_hlines<'a, DB: DrawingBackend + 'a>(
    chart: &mut PanelChart<'a, DB>,
    hlines: &[HLine],
    (t0, t1): (f64, f64),
) -> Result<(), DrawError> {
    for h in hlines {
        let style = stroke(h.color, 2);
        let anno = chart
            .draw_series(DashedLineSeries::new(
                vec![(t0, h.y), (t1, h.y)],
                10,
                6,
                style,
            ))
            .map_err(de)?;
        if let Some(label) = h.label {
            anno.label(label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 8, y), (x + 12, y), (x + 20, y)], style)
            });
        }
    }
    Ok(())
}

/// The series `lines` with their reduced points `pts`, each in the legend.
fn draw_lines<'a, DB: DrawingBackend + 'a>(
    chart: &mut PanelChart<'a, DB>,
    lines: &[Line],
    pts: Vec<Points>,
) -> Result<(), DrawError> {
    for (line, p) in lines.iter().zip(pts) {
        let style = stroke(line.color, line.width_px);
        let label = legend_label(line, !p.is_empty());
        chart
            .draw_series(LineSeries::new(p, style))
            .map_err(de)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    Ok(())
}

/// The legend, upper right.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut PanelChart<'a, DB>,
) -> Result<(), DrawError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FAMILY, 15))
        .draw()
        .map_err(de)?;
    Ok(())
}
