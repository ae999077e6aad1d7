//! Bar charts of scenario results: max and RMS tracking error per scenario and controller.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::panels::de;
use crate::{DrawError, PlotError};

/// One scenario × controller: max and RMS tracking error, deg.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBar {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Max |error| after the settling time, deg.
    pub max_error_deg: f64,
    /// RMS error after the settling time, deg.
    pub rms_error_deg: f64,
}

/// Size of the figure, px.
const SIZE_PX: (u32, u32) = (1600, 900);
/// Bottom of the log error axis, deg: every bar starts here.
const Y_MIN_DEG: f64 = 0.01;
/// Top of the log error axis, deg.
const Y_MAX_DEG: f64 = 100.0;
/// Lowest bar top, deg: a smaller error still shows as a sliver above [`Y_MIN_DEG`].
const BAR_FLOOR_DEG: f64 = 0.011;
/// Height of the scenario names, deg (just above [`Y_MIN_DEG`]).
const NAME_Y_DEG: f64 = 0.0125;
/// Controller colours, in order of first appearance (repeating after four).
const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// The chart: scenario slots (one unit each) on x, error in deg (log scale) on y.
type BarChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, LogCoord<f64>>>;

/// Draws max and RMS error (log scale) of every scenario side by side, one bar per controller,
/// to the PNG `path` (1600×900 px) (`polyknee batch --scenarios DIR --plot FILE`).
pub fn plot(results: &[ErrorBar], path: &std::path::Path) -> Result<(), PlotError> {
    let layout = Layout::of(results);
    let (w, h) = SIZE_PX;
    crate::with_png(path, w, h, |root| {
        let body = crate::header(
            root,
            "Scenarios: tracking error per controller",
            "max |error| (solid) and RMS (light), t >= run.settle_s, log scale",
        )?;
        let mut chart = bar_chart(&body, layout.slots())?;
        for (ci, c) in layout.controllers.iter().enumerate() {
            let bars = layout.bars(results, ci);
            draw_controller(
                &mut chart,
                c,
                controller_color(ci),
                &bars,
                layout.bar_width(),
            )?;
        }
        draw_scenario_names(&mut chart, &layout.scenarios)?;
        draw_legend(&mut chart)
    })
}

/// The scenarios and controllers of the results, each in order of first appearance.
#[derive(Debug, Clone, PartialEq)]
struct Layout<'r> {
    scenarios: Vec<&'r str>,
    controllers: Vec<&'r str>,
}

/// One result as drawn: left edge (scenario slots) and bar tops (deg, at least
/// [`BAR_FLOOR_DEG`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bar {
    x0: f64,
    max_deg: f64,
    rms_deg: f64,
}

impl<'r> Layout<'r> {
    fn of(results: &'r [ErrorBar]) -> Self {
        let mut layout = Layout {
            scenarios: Vec::new(),
            controllers: Vec::new(),
        };
        for r in results {
            if !layout.scenarios.contains(&r.scenario.as_str()) {
                layout.scenarios.push(&r.scenario);
            }
            if !layout.controllers.contains(&r.controller.as_str()) {
                layout.controllers.push(&r.controller);
            }
        }
        layout
    }

    /// Width of the x axis, scenario slots (at least one).
    fn slots(&self) -> f64 {
        self.scenarios.len().max(1) as f64
    }

    /// Width of one controller's share of a slot: the controllers fill 0.8 of it.
    fn bar_width(&self) -> f64 {
        0.8 / self.controllers.len().max(1) as f64
    }

    /// The bars of controller `ci`, in the order of the results.
    fn bars(&self, results: &[ErrorBar], ci: usize) -> Vec<Bar> {
        let w = self.bar_width();
        results
            .iter()
            .filter(|r| r.controller == self.controllers[ci])
            .filter_map(|r| {
                let si = self.scenarios.iter().position(|s| *s == r.scenario)? as f64;
                Some(Bar {
                    x0: si + 0.1 + ci as f64 * w,
                    max_deg: r.max_error_deg.max(BAR_FLOOR_DEG),
                    rms_deg: r.rms_error_deg.max(BAR_FLOOR_DEG),
                })
            })
            .collect()
    }
}

/// The colour of the `ci`th controller.
fn controller_color(ci: usize) -> RGBColor {
    COLORS[ci % COLORS.len()]
}

/// `c` mixed one part to two with white: the RMS bar's colour.
fn light(c: RGBColor) -> RGBColor {
    let mix = |v: u8| ((u16::from(v) + 2 * 255) / 3) as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// The chart over `slots` scenario slots with its mesh (no x labels: the names are drawn).
fn bar_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    slots: f64,
) -> Result<BarChart<'_, DB>, DrawError> {
    let font = crate::font::FAMILY;
    let mut chart = ChartBuilder::on(area)
        .margin(20)
        .x_label_area_size(60)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..slots, (Y_MIN_DEG..Y_MAX_DEG).log_scale())
        .map_err(de)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("error, deg")
        .label_style((font, 16))
        .draw()
        .map_err(de)?;
    Ok(chart)
}

/// The max bars of controller `name` (solid, in the legend) and its RMS bars (light) over them;
/// `w` is [`Layout::bar_width`].
fn draw_controller<DB: DrawingBackend>(
    chart: &mut BarChart<'_, DB>,
    name: &str,
    color: RGBColor,
    bars: &[Bar],
    w: f64,
) -> Result<(), DrawError> {
    let rect = |b: &Bar, top: f64, c: RGBColor| {
        Rectangle::new([(b.x0, Y_MIN_DEG), (b.x0 + w * 0.9, top)], c.filled())
    };
    chart
        .draw_series(bars.iter().map(|b| rect(b, b.max_deg, color)))
        .map_err(de)?
        .label(name.to_string())
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], color.filled()));
    chart
        .draw_series(bars.iter().map(|b| rect(b, b.rms_deg, light(color))))
        .map_err(de)?;
    Ok(())
}

/// The scenario names at the foot of their slots.
fn draw_scenario_names<DB: DrawingBackend>(
    chart: &mut BarChart<'_, DB>,
    scenarios: &[&str],
) -> Result<(), DrawError> {
    let font = crate::font::FAMILY;
    chart
        .draw_series(scenarios.iter().enumerate().map(|(i, name)| {
            Text::new(
                name.to_string(),
                (i as f64 + 0.1, NAME_Y_DEG),
                (font, 16).into_font(),
            )
        }))
        .map_err(de)?;
    Ok(())
}

/// The legend: one entry per controller.
fn draw_legend<'a, DB: DrawingBackend + 'a>(chart: &mut BarChart<'a, DB>) -> Result<(), DrawError> {
    chart
        .configure_series_labels()
        .label_font((crate::font::FAMILY, 18))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(de)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bar(scenario: &str, controller: &str, max_error_deg: f64) -> ErrorBar {
        ErrorBar {
            scenario: scenario.into(),
            controller: controller.into(),
            max_error_deg,
            rms_error_deg: 0.0,
        }
    }

    #[test]
    fn bars_sit_in_their_scenario_slot_in_controller_order() {
        let results = [
            bar("walk", "smc", 1.0),
            bar("stairs", "pid", 2.0),
            bar("stairs", "smc", 3.0),
        ];
        let layout = Layout::of(&results);
        assert_eq!(layout.scenarios, ["walk", "stairs"]);
        assert_eq!(layout.controllers, ["smc", "pid"]);
        assert_eq!(layout.slots(), 2.0);
        assert_eq!(layout.bar_width(), 0.4);
        let x0: Vec<f64> = layout.bars(&results, 0).iter().map(|b| b.x0).collect();
        assert_eq!(x0, [0.1, 1.1]);
        let pid = layout.bars(&results, 1);
        assert_eq!(pid.len(), 1);
        assert!((pid[0].x0 - 1.5).abs() < 1e-12);
        assert_eq!(pid[0].rms_deg, BAR_FLOOR_DEG);
    }

    #[test]
    fn no_results_still_give_one_slot_and_the_rms_colour_is_lighter() {
        let layout = Layout::of(&[]);
        assert_eq!((layout.slots(), layout.bar_width()), (1.0, 0.8));
        assert_eq!(light(RGBColor(0, 255, 30)), RGBColor(170, 255, 180));
        assert_eq!(controller_color(5), COLORS[1]);
    }
}
