//! Horizontal bar charts with confidence intervals, one panel per group (Figure 2: one
//! panel per suite), with optional dashed reference lines (external baselines).

use crate::plot::{DrawResult, Figure, LABEL, PALETTE, TICK, TITLE, font, linear_ticks, save};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One bar: label, value and its interval.
pub struct Bar {
    pub label: String,
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

pub struct BarPanel {
    pub title: String,
    pub x_label: String,
    pub bars: Vec<Bar>,
    /// Dashed vertical lines (label, value), e.g. published baselines.
    pub references: Vec<(String, f64)>,
}

const PANEL_W: u32 = 900;
const BAR_H: u32 = 70;
const PANEL_EXTRA_H: u32 = 260;
/// Room for the bar labels left of each panel.
const LABEL_AREA: u32 = 360;

/// Writes `<stem>.png` and `<stem>.svg` with `panels` side by side.
pub fn bar_panels(stem: &Path, panels: &[BarPanel]) -> Result<(), String> {
    if panels.is_empty() || panels.iter().any(|p| p.bars.is_empty()) {
        return Err(format!("{}: no bars to plot", stem.display()));
    }
    save(stem, &BarFigure { panels })
}

struct BarFigure<'a> {
    panels: &'a [BarPanel],
}

impl Figure for BarFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let most = self.panels.iter().map(|p| p.bars.len()).max().unwrap_or(1) as u32;
        (
            PANEL_W * self.panels.len() as u32,
            PANEL_EXTRA_H + BAR_H * most,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let areas = root.split_evenly((1, self.panels.len()));
        for (panel, area) in self.panels.iter().zip(&areas) {
            draw_panel(area, panel)?;
        }
        Ok(())
    }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPanel) -> DrawResult<DB> {
    let values = p
        .bars
        .iter()
        .flat_map(|b| [b.value, b.lo, b.hi])
        .chain(p.references.iter().map(|r| r.1))
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((0.0f64, 1.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    // Room on the right for the value printed after each whisker.
    let x = (lo - 0.02 * (hi - lo), hi + 0.14 * (hi - lo));
    let n = p.bars.len();
    // Room above the top bar for the reference lines' labels.
    let top = n as f64 - 0.4 + 0.45 * p.references.len() as f64;
    // Bar k (top to bottom) sits at y = n − 1 − k.
    let labels: Vec<String> = p.bars.iter().rev().map(|b| b.label.clone()).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, font(TITLE))
        .margin(20)
        .x_label_area_size(90)
        .y_label_area_size(LABEL_AREA)
        .build_cartesian_2d(x.0..x.1, -0.6..top)?;
    let fx = linear_ticks(x, 8);
    let fy = |v: &f64| {
        let k = v.round();
        if (v - k).abs() < 1e-9 && k >= 0.0 && (k as usize) < n {
            labels[k as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_y_mesh()
        .x_desc(&p.x_label)
        .axis_desc_style(font(LABEL))
        .label_style(font(TICK))
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .x_labels(8)
        .y_labels(n + 1)
        .y_label_formatter(&fy)
        .x_label_formatter(&fx)
        .y_label_style(font(TICK))
        .draw()?;
    for (k, (b, colour)) in p.bars.iter().zip(PALETTE.iter().cycle()).enumerate() {
        let y = (n - 1 - k) as f64;
        chart.draw_series([Rectangle::new(
            [(0.0, y - 0.32), (b.value, y + 0.32)],
            colour.mix(0.85).filled(),
        )])?;
        let whisker = BLACK.stroke_width(3);
        chart.draw_series([
            PathElement::new([(b.lo, y), (b.hi, y)], whisker),
            PathElement::new([(b.lo, y - 0.15), (b.lo, y + 0.15)], whisker),
            PathElement::new([(b.hi, y - 0.15), (b.hi, y + 0.15)], whisker),
        ])?;
        chart.draw_series([Text::new(
            format!("{:.2}", b.value),
            (b.hi + 0.01 * (x.1 - x.0), y + 0.1),
            font(TICK),
        )])?;
    }
    for (i, (label, v)) in p.references.iter().enumerate() {
        let style = BLACK.mix(0.7).stroke_width(2);
        let (y0, y1) = (-0.6, n as f64 - 0.4);
        let label_y = top - 0.1 - 0.45 * i as f64;
        let dashes: Vec<_> = (0..40)
            .map(|j| {
                let a = y0 + (y1 - y0) * j as f64 / 40.0;
                PathElement::new([(*v, a), (*v, a + 0.5 * (y1 - y0) / 40.0)], style)
            })
            .collect();
        chart.draw_series(dashes)?;
        chart.draw_series([Text::new(
            label.clone(),
            (*v + 0.005 * (x.1 - x.0), label_y),
            font(TICK),
        )])?;
    }
    Ok(())
}
