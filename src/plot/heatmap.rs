//! Heatmaps over a grid, side by side in one figure, each with its colour bar and an
//! optional hatched mask.

use super::{
    DrawResult, Figure, LABEL, TICK, TITLE, extent, font, linear_ticks, output, padded, save,
};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

const PANEL_SIZE: (u32, u32) = (760, 720);
/// Room under the heatmap panels for the mask's legend.
const MASK_LEGEND_H: u32 = 56;
/// Colour bar with its tick labels, its rotated label and the gap to the next panel.
const COLOUR_BAR_W: u32 = 230;
const COLOUR_LABEL_W: u32 = 70;
/// Pixels between the hatch lines of a masked region.
const HATCH_GAP: f64 = 16.0;
const NAN_CELL: RGBColor = RGBColor(0xDD, 0xDD, 0xDD);

/// A heatmap over a grid: `values[i][j]` at `(xs[j], ys[i])`, with a colour bar; cells where
/// `mask[i][j]` is true are hatched and outlined (e.g. "ν* at the floor").
pub struct Heatmap<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    /// Cell centres, strictly increasing.
    pub xs: &'a [f64],
    /// Cell centres, strictly increasing.
    pub ys: &'a [f64],
    pub values: &'a [Vec<f64>],
    pub mask: Option<&'a [Vec<bool>]>,
    pub mask_label: &'a str,
    pub colour_label: &'a str,
}

/// Writes `<stem>.png` and `<stem>.svg`; `panels` are drawn side by side in one figure
/// (e.g. mean, variance, ν*) so that they can be compared cell by cell.
pub fn heatmaps(stem: &Path, panels: &[Heatmap]) -> Result<(), String> {
    let fail = |msg: String| format!("{}: {msg}", output(stem, "png").display());
    if panels.is_empty() {
        return Err(fail("no heatmap panels to plot".into()));
    }
    let prepared = panels
        .iter()
        .enumerate()
        .map(|(k, p)| prepare_panel(p).map_err(|e| fail(format!("panel {k} ({}): {e}", p.title))))
        .collect::<Result<Vec<_>, _>>()?;
    let legend = panels
        .iter()
        .any(|p| p.mask.is_some() && !p.mask_label.is_empty());
    let figure = HeatmapFigure {
        panels: prepared,
        legend_h: if legend { MASK_LEGEND_H } else { 0 },
    };
    save(stem, &figure)
}

struct Panel<'a> {
    map: &'a Heatmap<'a>,
    x_edges: Vec<f64>,
    y_edges: Vec<f64>,
    colour_range: (f64, f64),
}

fn prepare_panel<'a>(map: &'a Heatmap<'a>) -> Result<Panel<'a>, String> {
    let x_edges = cell_edges(map.xs).ok_or("xs must be finite, strictly increasing, non-empty")?;
    let y_edges = cell_edges(map.ys).ok_or("ys must be finite, strictly increasing, non-empty")?;
    let (rows, cols) = (map.ys.len(), map.xs.len());
    let shape = format!("{rows} rows (ys) of {cols} columns (xs)");
    if !has_shape(map.values, rows, cols) {
        return Err(format!("values must be {shape}"));
    }
    if map.mask.is_some_and(|mask| !has_shape(mask, rows, cols)) {
        return Err(format!("mask must be {shape}"));
    }
    let finite = map
        .values
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite());
    let (lo, hi) = extent(finite).ok_or("no finite values")?;
    let colour_range = if lo < hi { (lo, hi) } else { padded(lo, hi) };
    Ok(Panel {
        map,
        x_edges,
        y_edges,
        colour_range,
    })
}

fn has_shape<T>(table: &[Vec<T>], rows: usize, cols: usize) -> bool {
    table.len() == rows && table.iter().all(|row| row.len() == cols)
}

/// Cell boundaries halfway between neighbouring centres (half a step beyond the ends).
fn cell_edges(centres: &[f64]) -> Option<Vec<f64>> {
    let ok = centres.iter().all(|c| c.is_finite()) && centres.windows(2).all(|w| w[0] < w[1]);
    let (&first, &last) = (centres.first()?, centres.last()?);
    let n = centres.len();
    if n == 1 {
        let (lo, hi) = padded(first, first);
        return ok.then_some(vec![lo, hi]);
    }
    let (head, tail) = (centres[1] - first, last - centres[n - 2]);
    let middle = centres.windows(2).map(|w| (w[0] + w[1]) / 2.0);
    let edges: Vec<f64> = std::iter::once(first - head / 2.0)
        .chain(middle)
        .chain([last + tail / 2.0])
        .collect();
    (ok && edges.iter().all(|e| e.is_finite())).then_some(edges)
}

struct HeatmapFigure<'a> {
    panels: Vec<Panel<'a>>,
    legend_h: u32,
}

impl Figure for HeatmapFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.panels.len() as u32;
        (PANEL_SIZE.0 * n, PANEL_SIZE.1 + self.legend_h)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let areas = root.split_evenly((1, self.panels.len()));
        for (panel, area) in self.panels.iter().zip(&areas) {
            let (body, legend) = area.split_vertically(PANEL_SIZE.1);
            draw_panel(&body, panel)?;
            if panel.map.mask.is_some() && !panel.map.mask_label.is_empty() {
                draw_mask_legend(&legend, panel.map.mask_label)?;
            }
        }
        Ok(())
    }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> DrawResult<DB> {
    let map = panel.map;
    let (xe, ye) = (&panel.x_edges, &panel.y_edges);
    let (x, y) = ((xe[0], xe[xe.len() - 1]), (ye[0], ye[ye.len() - 1]));
    let (main, bar) = area.split_horizontally(PANEL_SIZE.0 - COLOUR_BAR_W);
    let mut chart = ChartBuilder::on(&main)
        .caption(map.title, font(TITLE))
        .margin(20)
        .x_label_area_size(80)
        .y_label_area_size(110)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(map.x_label)
        .y_desc(map.y_label)
        .axis_desc_style(font(LABEL))
        .label_style(font(TICK))
        .x_label_formatter(&linear_ticks(x, 6))
        .y_label_formatter(&linear_ticks(y, 8))
        .x_labels(6)
        .y_labels(8)
        .set_all_tick_mark_size(8)
        .draw()?;
    let (lo, hi) = panel.colour_range;
    let colour = |v: f64| {
        if v.is_finite() {
            ViridisRGB.get_color_normalized(v, lo, hi)
        } else {
            NAN_CELL
        }
    };
    let cells = map.values.iter().enumerate().flat_map(|(i, row)| {
        row.iter().enumerate().map(move |(j, &v)| {
            Rectangle::new([(xe[j], ye[i]), (xe[j + 1], ye[i + 1])], colour(v).filled())
        })
    });
    chart.draw_series(cells)?;
    if let Some(mask) = map.mask {
        let masked = |i: usize, j: usize| mask.get(i).and_then(|r| r.get(j)) == Some(&true);
        // Cell diagonals on every `every`-th diagonal of the grid join into hatch lines
        // about HATCH_GAP pixels apart: a hatch in every small cell would paint the
        // region solid and hide the values under it.
        let (cols_px, rows_px) = chart.plotting_area().get_pixel_range();
        let cell_px = ((cols_px.end - cols_px.start) as f64 / map.xs.len() as f64)
            .min((rows_px.end - rows_px.start) as f64 / map.ys.len() as f64);
        let every = (HATCH_GAP / cell_px.max(1.0)).ceil().max(1.0) as usize;
        let mut hatches = Vec::new();
        let mut outline = Vec::new();
        for (i, j) in (0..map.ys.len()).flat_map(|i| (0..map.xs.len()).map(move |j| (i, j))) {
            if !masked(i, j) {
                continue;
            }
            let (x0, x1, y0, y1) = (xe[j], xe[j + 1], ye[i], ye[i + 1]);
            if (j + map.ys.len() - i).is_multiple_of(every) {
                hatches.push([(x0, y0), (x1, y1)]);
            }
            // Edges towards unmasked cells (or the border) trace the region's contour.
            let sides = [
                (j == 0 || !masked(i, j - 1), [(x0, y0), (x0, y1)]),
                (!masked(i, j + 1), [(x1, y0), (x1, y1)]),
                (i == 0 || !masked(i - 1, j), [(x0, y0), (x1, y0)]),
                (!masked(i + 1, j), [(x0, y1), (x1, y1)]),
            ];
            outline.extend(sides.into_iter().filter(|s| s.0).map(|s| s.1));
        }
        // Black on a white halo stays visible on both ends of the colour map.
        for (segments, width) in [(&hatches, 2), (&outline, 3)] {
            let halo = segments
                .iter()
                .map(|s| PathElement::new(*s, WHITE.stroke_width(width + 3)));
            chart.draw_series(halo)?;
            let line = segments
                .iter()
                .map(|s| PathElement::new(*s, BLACK.stroke_width(width)));
            chart.draw_series(line)?;
        }
    }
    // The colour bar spans exactly the heatmap's height.
    let (_, rows) = chart.plotting_area().get_pixel_range();
    let top = rows.start - bar.get_pixel_range().1.start;
    let bar = bar.shrink((0, top), (COLOUR_BAR_W, rows.end - rows.start));
    // plotters draws the rotated colour label just outside the label area: keep a margin.
    let mut scale = ChartBuilder::on(&bar)
        .margin_left(12)
        .margin_right(COLOUR_LABEL_W)
        .right_y_label_area_size(COLOUR_BAR_W - 12 - 30 - COLOUR_LABEL_W)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    scale
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(map.colour_label)
        .axis_desc_style(font(LABEL))
        .label_style(font(TICK))
        .y_label_formatter(&linear_ticks((lo, hi), 8))
        .set_all_tick_mark_size(8)
        .y_labels(8)
        .draw()?;
    let steps = 128.0;
    let strip = (0..128).map(f64::from).map(|k| {
        let v = |k: f64| lo + (hi - lo) * k / steps;
        Rectangle::new(
            [(0.0, v(k)), (1.0, v(k + 1.0))],
            colour(v(k + 0.5)).filled(),
        )
    });
    scale.draw_series(strip)?;
    Ok(())
}

/// A hatched swatch and the mask's meaning, under the panel so it hides no cell.
fn draw_mask_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: &str,
) -> DrawResult<DB> {
    let (x, y) = (130, 10);
    let swatch = [(x, y), (x + 40, y + 30)];
    area.draw(&Rectangle::new(swatch, ViridisRGB.get_color(0.5).filled()))?;
    // Rising left to right, as the hatches in the panels (their y axis points up).
    let hatch = [(x, y + 30), (x + 40, y)];
    area.draw(&PathElement::new(hatch, BLACK.stroke_width(2)))?;
    area.draw(&Rectangle::new(swatch, BLACK.stroke_width(3)))?;
    let style = font(TICK).pos(Pos::new(HPos::Left, VPos::Center));
    area.draw_text(label, &style, (x + 54, y + 15))
}

#[cfg(test)]
mod tests {
    use super::super::png_size;
    use super::*;

    fn write_examples(dir: &Path) -> std::path::PathBuf {
        let xs: Vec<f64> = (0..12).map(|j| 0.1 * j as f64).collect();
        let ys: Vec<f64> = (0..9).map(|i| 0.5 + 0.05 * i as f64).collect();
        let table = |f: &dyn Fn(f64, f64) -> f64| -> Vec<Vec<f64>> {
            ys.iter()
                .map(|&y| xs.iter().map(|&x| f(x, y)).collect())
                .collect()
        };
        let mean = table(&|x, y| x * y);
        let mut var = table(&|x, y| 1e-4 * (x - y).powi(2));
        var[0][0] = f64::NAN;
        let nu = table(&|x, y| (x - 0.5 * y).max(0.0));
        let mask: Vec<Vec<bool>> = nu
            .iter()
            .map(|r| r.iter().map(|&v| v == 0.0).collect())
            .collect();
        let panel = |title, values, colour_label| Heatmap {
            title,
            x_label: "ε",
            y_label: "γ",
            xs: &xs,
            ys: &ys,
            values,
            mask: Some(&mask),
            mask_label: "ν* at the floor",
            colour_label,
        };
        let maps = dir.join("grid");
        let panels = [
            panel("Mean", &mean, "return"),
            panel("Variance", &var, "variance"),
            panel("ν*", &nu, "ν*"),
        ];
        heatmaps(&maps, &panels).unwrap();
        maps
    }

    #[test]
    fn heatmaps_write_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let maps = write_examples(dir.path());
        let height = PANEL_SIZE.1 + MASK_LEGEND_H;
        assert_eq!(png_size(&output(&maps, "png")), (3 * PANEL_SIZE.0, height));
        let svg = std::fs::read_to_string(output(&maps, "svg")).unwrap();
        for text in ["Mean", "Variance", "ν*", "ν* at the floor"] {
            assert!(svg.contains(text), "SVG lacks {text:?}");
        }
    }

    #[test]
    fn heatmaps_bad_input_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("bad");
        let name = stem.display().to_string();
        let values = vec![vec![f64::NAN; 2]];
        let map = Heatmap {
            title: "t",
            x_label: "x",
            y_label: "y",
            xs: &[0.0, 1.0],
            ys: &[0.0],
            values: &values,
            mask: None,
            mask_label: "",
            colour_label: "v",
        };
        let err = heatmaps(&stem, &[map]).unwrap_err();
        assert!(
            err.contains(&name) && err.contains("no finite values"),
            "{err}"
        );
        assert!(heatmaps(&stem, &[]).unwrap_err().contains(&name));
        assert!(!std::fs::exists(output(&stem, "png")).unwrap());
    }

    /// Writes the examples to /tmp/successrl-plots for a look by eye.
    #[test]
    #[ignore]
    fn heatmaps_examples_to_tmp() {
        let dir = Path::new("/tmp/successrl-plots");
        std::fs::create_dir_all(dir).unwrap();
        write_examples(dir);
    }
}
