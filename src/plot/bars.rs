//! Horizontal bar charts with confidence intervals, one panel per group (Figure 2: one
//! panel per suite), with optional dashed reference lines (external baselines).

use super::{DrawResult, Figure, LABEL, PALETTE, TICK, TITLE, font, linear_ticks, save};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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
    /// The x axis reaches at least this far (panels of one figure on one scale, e.g.
    /// 100 for shares in %).
    pub x_max: Option<f64>,
}

const PANEL_W: u32 = 900;
const BAR_H: u32 = 70;
const PANEL_EXTRA_H: u32 = 260;
const MARGIN: u32 = 20;
/// Pixels between a whisker's end and the value printed after it, and between a bar's
/// label and the axis.
const GAP: u32 = 14;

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
    let hi = hi.max(p.x_max.unwrap_or(hi));
    let n = p.bars.len();
    let value_text = |b: &Bar| format!("{:.2}", b.value);
    let width = |text: &str| area.estimate_text_size(text, &font(TICK)).map(|(w, _)| w);
    // The label area is as wide as the longest label, not a fixed share of the panel.
    let mut label_w = 0;
    for b in &p.bars {
        label_w = label_w.max(width(&b.label)?);
    }
    let label_area = label_w + 2 * GAP;
    // The x range ends where the widest value printed after its whisker fits: a whisker
    // at fraction f of the plot needs f·P + room ≤ P pixels of a plot P pixels wide.
    let plot_px = f64::from(
        area.dim_in_pixel()
            .0
            .saturating_sub(label_area + 2 * MARGIN),
    );
    let x0 = lo - 0.02 * (hi - lo);
    let mut x1 = hi + 0.02 * (hi - lo);
    for b in p.bars.iter().filter(|b| b.hi.is_finite()) {
        let room = f64::from(width(&value_text(b))? + 2 * GAP);
        if room < plot_px {
            x1 = x1.max(x0 + (b.hi - x0) * plot_px / (plot_px - room));
        }
    }
    let x = (x0, x1);
    // Room above the top bar for the reference lines' labels.
    let top = n as f64 - 0.4 + 0.45 * p.references.len() as f64;
    // Bar k (top to bottom) sits at y = n − 1 − k.
    let labels: Vec<String> = p.bars.iter().rev().map(|b| b.label.clone()).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, font(TITLE))
        .margin(MARGIN)
        .x_label_area_size(90)
        .y_label_area_size(label_area)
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
    let px_to_x = (x.1 - x.0) / plot_px.max(1.0);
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
        // After the upper whisker's cap, centred on the bar, so it never touches the
        // interval (nor a bar's end, which the whisker is at or beyond).
        let end = if b.hi.is_finite() {
            b.hi.max(b.value)
        } else {
            b.value
        };
        let style = font(TICK).pos(Pos::new(HPos::Left, VPos::Center));
        chart.draw_series([Text::new(
            value_text(b),
            (end + f64::from(GAP) * px_to_x, y),
            style,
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
