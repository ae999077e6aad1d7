//! Bar charts of scenario results: max and RMS tracking error per scenario and controller.

use crate::PlotError;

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

/// Draws max and RMS error (log scale) of every scenario side by side, one bar per controller,
/// to the PNG `path` (1600×900 px) (`polyknee batch --scenarios DIR --plot FILE`).
pub fn plot(results: &[ErrorBar], path: &std::path::Path) -> Result<(), PlotError> {
    use plotters::prelude::*;
    let mut scenarios: Vec<&str> = Vec::new();
    let mut controllers: Vec<&str> = Vec::new();
    for r in results {
        if !scenarios.contains(&r.scenario.as_str()) {
            scenarios.push(&r.scenario);
        }
        if !controllers.contains(&r.controller.as_str()) {
            controllers.push(&r.controller);
        }
    }
    let colors = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
    ];
    let font = crate::font::FAMILY;
    let n = scenarios.len().max(1) as f64;
    let w = 0.8 / controllers.len().max(1) as f64;
    crate::with_png(path, 1600, 900, |root| {
        let de = |e: &dyn std::fmt::Display| crate::DrawError(e.to_string());
        let body = crate::header(
            root,
            "Scenarios: tracking error per controller",
            "max |error| (solid) and RMS (light), t >= run.settle_s, log scale",
        )?;
        let mut chart = ChartBuilder::on(&body)
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..n, (0.01f64..100.0).log_scale())
            .map_err(|e| de(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("error, deg")
            .label_style((font, 16))
            .draw()
            .map_err(|e| de(&e))?;
        for (ci, c) in controllers.iter().enumerate() {
            let color = colors[ci % colors.len()];
            let bars = results
                .iter()
                .filter(|r| r.controller == *c)
                .filter_map(|r| {
                    let si = scenarios.iter().position(|s| *s == r.scenario)? as f64;
                    let x0 = si + 0.1 + ci as f64 * w;
                    Some((x0, r.max_error_deg.max(0.011), r.rms_error_deg.max(0.011)))
                });
            let bars: Vec<(f64, f64, f64)> = bars.collect();
            chart
                .draw_series(bars.iter().map(|&(x0, max, _)| {
                    Rectangle::new([(x0, 0.01), (x0 + w * 0.9, max)], color.filled())
                }))
                .map_err(|e| de(&e))?
                .label(c.to_string())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 14, y + 6)], color.filled())
                });
            chart
                .draw_series(bars.iter().map(|&(x0, _, rms)| {
                    let light = RGBColor(
                        ((u16::from(color.0) + 2 * 255) / 3) as u8,
                        ((u16::from(color.1) + 2 * 255) / 3) as u8,
                        ((u16::from(color.2) + 2 * 255) / 3) as u8,
                    );
                    Rectangle::new([(x0, 0.01), (x0 + w * 0.9, rms)], light.filled())
                }))
                .map_err(|e| de(&e))?;
        }
        chart
            .draw_series(scenarios.iter().enumerate().map(|(i, name)| {
                Text::new(
                    name.to_string(),
                    (i as f64 + 0.1, 0.0125),
                    (font, 16).into_font(),
                )
            }))
            .map_err(|e| de(&e))?;
        chart
            .configure_series_labels()
            .label_font((font, 18))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| de(&e))?;
        Ok(())
    })
}
