//! Figures (PNG and SVG) for experiment results.
//!
//! The font is embedded so that text renders the same on a bare CI machine as on a
//! laptop: nothing here reads system fonts.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans-LICENSE.txt`).
const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// Registered as the generic family so SVG viewers fall back to a sans face too.
const FAMILY: &str = "sans-serif";
pub(crate) const TITLE: u32 = 40;
pub(crate) const LABEL: u32 = 30;
pub(crate) const TICK: u32 = 24;
/// Okabe–Ito, ordered so the low-contrast yellow comes last.
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(0x00, 0x72, 0xB2),
    RGBColor(0xD5, 0x5E, 0x00),
    RGBColor(0x00, 0x9E, 0x73),
    RGBColor(0xE6, 0x9F, 0x00),
    RGBColor(0xCC, 0x79, 0xA7),
    RGBColor(0x56, 0xB4, 0xE9),
    RGBColor(0x00, 0x00, 0x00),
    RGBColor(0xF0, 0xE4, 0x42),
];
const LINE_SIZE: (u32, u32) = (1200, 800);
const PANEL_SIZE: (u32, u32) = (760, 720);
/// Room under the heatmap panels for the mask's legend.
const MASK_LEGEND_H: u32 = 56;
/// Colour bar with its tick labels, its rotated label and the gap to the next panel.
const COLOUR_BAR_W: u32 = 230;
const COLOUR_LABEL_W: u32 = 70;
/// Pixels between the hatch lines of a masked region.
const HATCH_GAP: f64 = 16.0;
const NAN_CELL: RGBColor = RGBColor(0xDD, 0xDD, 0xDD);

/// One line of a line plot: points (x, mean) with an optional band (lo, hi) drawn shaded.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// (x, lo, hi), e.g. a confidence interval around the mean.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

pub struct LinePlot<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub log_x: bool,
    pub log_y: bool,
    pub series: &'a [Series],
    /// An x-range drawn grey behind the data (e.g. the offline phase), with its label.
    pub shade_x: Option<(f64, f64, &'a str)>,
}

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

/// Writes `<stem>.png` (1200×800) and `<stem>.svg`.
pub fn line_plot(stem: &Path, plot: &LinePlot) -> Result<(), String> {
    let fail = |msg: &str| format!("{}: {msg}", output(stem, "png").display());
    if plot.series.is_empty() {
        return Err(fail("no series to plot"));
    }
    let keep = |x: f64, y: f64| {
        x.is_finite() && y.is_finite() && (!plot.log_x || x > 0.0) && (!plot.log_y || y > 0.0)
    };
    let series: Vec<Line> = plot
        .series
        .iter()
        .zip(PALETTE.iter().cycle())
        .map(|(s, &colour)| Line {
            label: &s.label,
            colour,
            points: s
                .points
                .iter()
                .copied()
                .filter(|&(x, y)| keep(x, y))
                .collect(),
            band: s
                .band
                .iter()
                .flatten()
                .copied()
                .filter(|&(x, lo, hi)| keep(x, lo) && keep(x, hi))
                .collect(),
        })
        .collect();
    let xs = series.iter().flat_map(|s| {
        let band = s.band.iter().map(|b| b.0);
        s.points.iter().map(|p| p.0).chain(band)
    });
    let ys = series.iter().flat_map(|s| {
        let band = s.band.iter().flat_map(|b| [b.1, b.2]);
        s.points.iter().map(|p| p.1).chain(band)
    });
    let nothing = "nothing to plot (all points NaN, or non-positive on a log axis)";
    let x = axis_range(xs, plot.log_x).ok_or_else(|| fail(nothing))?;
    let y = axis_range(ys, plot.log_y).ok_or_else(|| fail(nothing))?;
    let figure = LineFigure {
        plot,
        legend: quietest_corner(&series, x, y, plot.log_x, plot.log_y),
        series,
        x,
        y,
    };
    save(stem, &figure)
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

/// A figure that can be drawn on any backend, so PNG and SVG share one drawing routine.
pub(crate) trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

pub(crate) type DrawResult<DB> =
    Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

pub(crate) fn save(stem: &Path, figure: &impl Figure) -> Result<(), String> {
    static FONT: OnceLock<bool> = OnceLock::new();
    let png = output(stem, "png");
    if !*FONT.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()) {
        return Err(format!("{}: the embedded font is invalid", png.display()));
    }
    let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
    (figure.draw(&root).and_then(|()| root.present()))
        .map_err(|e| format!("{}: {e}", png.display()))?;
    let svg = output(stem, "svg");
    let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
    (figure.draw(&root).and_then(|()| root.present()))
        .map_err(|e| format!("{}: {e}", svg.display()))
}

/// `<stem>.<ext>`, keeping any dots already in the stem (e.g. `lr0.1`).
pub(crate) fn output(stem: &Path, ext: &str) -> PathBuf {
    let mut name = stem.as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    name.into()
}

pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().into()
}

/// The data range with a 5% margin (in log space on a log axis); `None` without data.
fn axis_range(values: impl Iterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let (lo, hi) = extent(values.map(|v| if log { v.log10() } else { v }))?;
    let (mut lo, mut hi) = padded(lo, hi);
    if log && hi.floor() < lo.ceil() {
        // Log ticks sit on powers of ten: make sure the axis holds at least one.
        (lo, hi) = (lo.floor(), hi.ceil());
    }
    let (lo, hi) = if log {
        (10f64.powf(lo), 10f64.powf(hi))
    } else {
        (lo, hi)
    };
    (lo.is_finite() && hi.is_finite() && lo < hi).then_some((lo, hi))
}

fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    (lo <= hi).then_some((lo, hi))
}

/// Widens `[lo, hi]` by 5%, or around a constant so that the range is never empty.
pub(crate) fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.05 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// A tick label with just enough digits for ticks `step` apart, scientific for
/// very large or small magnitudes (so 1e-6 never prints as "0.00000").
fn tick(v: f64, step: f64) -> String {
    let step_exp = step.log10().floor();
    let decimals = (-step_exp).max(0.0) as usize;
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    if step_exp >= -3.0 && v.abs() < 1e5 {
        format!("{v:.decimals$}")
    } else if v == 0.0 {
        "0".into()
    } else {
        let digits = (v.abs().log10().floor() - step_exp).max(0.0) as usize;
        format!("{v:.digits$e}")
    }
}

fn log_tick(v: &f64) -> String {
    tick(*v, 10f64.powf(v.log10().floor()))
}

/// Labelled and grid ticks of a log axis: plotters only labels whole decades, which
/// leaves an axis over one or two decades with hardly any labels.
fn log_key_points((lo, hi): (f64, f64)) -> (Vec<f64>, Vec<f64>) {
    let (first, last) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let every = ((last - first) / 8).max(1);
    let mantissas: &[f64] = if last - first <= 3 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    for k in first..=last {
        for m in 1..10 {
            let v = f64::from(m) * 10f64.powi(k);
            if (lo..=hi).contains(&v) {
                light.push(v);
                if (k - first) % every == 0 && mantissas.contains(&f64::from(m)) {
                    bold.push(v);
                }
            }
        }
    }
    (bold, light)
}

/// Formats the ticks of a linear axis over `(lo, hi)` with at most `n` ticks, which
/// plotters spaces by the smallest step of 1, 2 or 5 × 10^k that fits.
pub(crate) fn linear_ticks((lo, hi): (f64, f64), n: usize) -> impl Fn(&f64) -> String {
    let (span, n) = (hi - lo, n as f64);
    let base = 10f64.powf((span / n).log10().floor());
    let fits = |&step: &f64| span / step < n;
    let step = [1.0, 2.0, 5.0].map(|m| m * base).into_iter().find(fits);
    move |v| tick(*v, step.unwrap_or(10.0 * base))
}

struct Line<'a> {
    label: &'a str,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
    band: Vec<(f64, f64, f64)>,
}

struct LineFigure<'a> {
    plot: &'a LinePlot<'a>,
    series: Vec<Line<'a>>,
    x: (f64, f64),
    y: (f64, f64),
    legend: SeriesLabelPosition,
}

/// The plot corner holding the fewest data points, so the legend hides as little as
/// possible (learning curves tend to end in the upper right, the default corner).
fn quietest_corner(
    series: &[Line],
    x: (f64, f64),
    y: (f64, f64),
    log_x: bool,
    log_y: bool,
) -> SeriesLabelPosition {
    let frac = |v: f64, (lo, hi): (f64, f64), log: bool| {
        if log {
            (v / lo).ln() / (hi / lo).ln()
        } else {
            (v - lo) / (hi - lo)
        }
    };
    let points: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| {
            let band = s.band.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]);
            s.points.iter().copied().chain(band)
        })
        .map(|(px, py)| (frac(px, x, log_x), frac(py, y, log_y)))
        .collect();
    use SeriesLabelPosition::*;
    // (corner, legend box in axis fractions: right side?, top side?)
    [
        (UpperRight, true, true),
        (UpperLeft, false, true),
        (LowerRight, true, false),
        (LowerLeft, false, false),
    ]
    .into_iter()
    .min_by_key(|&(_, right, top)| {
        let inside = |&&(fx, fy): &&(f64, f64)| {
            (if right { fx > 0.55 } else { fx < 0.45 }) && (if top { fy > 0.6 } else { fy < 0.4 })
        };
        points.iter().filter(inside).count()
    })
    .map_or(UpperRight, |(corner, _, _)| corner)
}

impl Figure for LineFigure<'_> {
    fn size(&self) -> (u32, u32) {
        LINE_SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let (x, y) = (self.x.0..self.x.1, self.y.0..self.y.1);
        let log = |r: std::ops::Range<f64>| {
            let (bold, light) = log_key_points((r.start, r.end));
            r.log_scale().with_key_points(bold).with_light_points(light)
        };
        match (self.plot.log_x, self.plot.log_y) {
            (false, false) => self.draw_on(root, x, y),
            (true, false) => self.draw_on(root, log(x), y),
            (false, true) => self.draw_on(root, x, log(y)),
            (true, true) => self.draw_on(root, log(x), log(y)),
        }
    }
}

impl LineFigure<'_> {
    /// Generic over the axis kinds because linear and log axes are different types.
    fn draw_on<DB, X, Y>(&self, root: &DrawingArea<DB, Shift>, x: X, y: Y) -> DrawResult<DB>
    where
        DB: DrawingBackend,
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut chart = ChartBuilder::on(root)
            .caption(self.plot.title, font(TITLE))
            .margin(24)
            .x_label_area_size(80)
            .y_label_area_size(120)
            .build_cartesian_2d(x, y)?;
        let (fx, fy) = (linear_ticks(self.x, 10), linear_ticks(self.y, 10));
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(self.plot.x_label)
            .y_desc(self.plot.y_label)
            .axis_desc_style(font(LABEL))
            .label_style(font(TICK))
            .bold_line_style(BLACK.mix(0.12))
            .light_line_style(BLACK.mix(0.04))
            .x_labels(10)
            .y_labels(10)
            .set_all_tick_mark_size(8)
            .x_label_formatter(if self.plot.log_x { &log_tick } else { &fx })
            .y_label_formatter(if self.plot.log_y { &log_tick } else { &fy });
        mesh.draw()?;
        if let Some((from, to, label)) = self.plot.shade_x {
            let grey = BLACK.mix(0.10);
            chart
                .draw_series([Rectangle::new(
                    [(from, self.y.0), (to, self.y.1)],
                    grey.filled(),
                )])?
                .label(label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 8), (x + 36, y + 8)], grey.filled()));
        }
        // Bands first, so that no line is hidden under another series' band.
        for s in self.series.iter().filter(|s| !s.band.is_empty()) {
            let upper = s.band.iter().map(|&(x, _, hi)| (x, hi));
            let lower = s.band.iter().rev().map(|&(x, lo, _)| (x, lo));
            let outline: Vec<_> = upper.chain(lower).collect();
            chart.draw_series([Polygon::new(outline, s.colour.mix(0.18).filled())])?;
        }
        for s in &self.series {
            let style = s.colour.stroke_width(3);
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))?
                .label(s.label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 36, y)], style));
        }
        chart
            .configure_series_labels()
            .position(self.legend.clone())
            .margin(16)
            .legend_area_size(44)
            .label_font(font(TICK))
            .background_style(WHITE)
            .border_style(BLACK.mix(0.5))
            .draw()
    }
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
    use super::*;

    /// Width and height from a PNG's IHDR chunk.
    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(
            &bytes[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} is not a PNG",
            path.display()
        );
        let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
        (be(16), be(20))
    }

    fn curves() -> Vec<Series> {
        let names = ["Q-learning", "success (ν = 0.1)", "success (ν = 0.5)"];
        (0..3)
            .map(|k| {
                let f =
                    |t: f64| (1.0 - (-t / (60.0 + 40.0 * k as f64)).exp()) * (1.0 + 0.2 * k as f64);
                let xs = (1..=100).map(|i| i as f64 * 5.0);
                let mut points: Vec<_> = xs.clone().map(|t| (t, f(t))).collect();
                points[10].1 = f64::NAN;
                Series {
                    label: names[k].into(),
                    points,
                    band: Some(xs.map(|t| (t, f(t) - 0.1, f(t) + 0.1)).collect()),
                }
            })
            .collect()
    }

    fn write_examples(dir: &Path) -> (PathBuf, PathBuf) {
        let series = curves();
        let lines = dir.join("curves");
        let plot = LinePlot {
            title: "Return during training",
            x_label: "episode",
            y_label: "mean return",
            log_x: false,
            log_y: false,
            series: &series,
            shade_x: None,
        };
        line_plot(&lines, &plot).unwrap();
        let log = LinePlot {
            log_x: true,
            log_y: true,
            ..plot
        };
        line_plot(&dir.join("curves-log"), &log).unwrap();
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
        (lines, maps)
    }

    #[test]
    fn plot_writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let (lines, maps) = write_examples(dir.path());
        assert_eq!(png_size(&output(&lines, "png")), LINE_SIZE);
        let svg = std::fs::read_to_string(output(&lines, "svg")).unwrap();
        for text in [
            "Return during training",
            "Q-learning",
            "success (ν = 0.1)",
            "success (ν = 0.5)",
        ] {
            assert!(svg.contains(text), "SVG lacks {text:?}");
        }
        let height = PANEL_SIZE.1 + MASK_LEGEND_H;
        assert_eq!(png_size(&output(&maps, "png")), (3 * PANEL_SIZE.0, height));
        let svg = std::fs::read_to_string(output(&maps, "svg")).unwrap();
        for text in ["Mean", "Variance", "ν*", "ν* at the floor"] {
            assert!(svg.contains(text), "SVG lacks {text:?}");
        }
    }

    #[test]
    fn plot_log_axes_and_constant_series() {
        let dir = tempfile::tempdir().unwrap();
        let series = [Series {
            label: "flat".into(),
            points: vec![(0.0, 2.0), (1e-3, 2.0), (1e-1, 2.0), (-1.0, 2.0)],
            band: None,
        }];
        for (log_x, log_y) in [(false, false), (true, false), (false, true), (true, true)] {
            let plot = LinePlot {
                title: "t",
                x_label: "x",
                y_label: "y",
                log_x,
                log_y,
                series: &series,
                shade_x: None,
            };
            line_plot(&dir.path().join(format!("flat{log_x}{log_y}")), &plot).unwrap();
        }
    }

    #[test]
    fn plot_bad_input_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("bad");
        let name = stem.display().to_string();
        let plot = |series| LinePlot {
            title: "t",
            x_label: "x",
            y_label: "y",
            log_x: false,
            log_y: true,
            series,
            shade_x: None,
        };
        let err = line_plot(&stem, &plot(&[])).unwrap_err();
        assert!(err.contains(&name), "{err}");
        let nan = [Series {
            label: "nan".into(),
            points: vec![(f64::NAN, 1.0), (1.0, f64::NAN), (2.0, -1.0)],
            band: Some(vec![(1.0, f64::NAN, 2.0)]),
        }];
        let err = line_plot(&stem, &plot(&nan)).unwrap_err();
        assert!(
            err.contains(&name) && err.contains("nothing to plot"),
            "{err}"
        );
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
        let missing = dir.path().join("no/such/dir/fig");
        let series = curves();
        let err = line_plot(&missing, &plot(&series)).unwrap_err();
        assert!(err.contains(&missing.display().to_string()), "{err}");
        assert!(!std::fs::exists(output(&stem, "png")).unwrap());
    }

    /// Writes the examples to /tmp/successrl-plots for a look by eye.
    #[test]
    #[ignore]
    fn plot_examples_to_tmp() {
        let dir = Path::new("/tmp/successrl-plots");
        std::fs::create_dir_all(dir).unwrap();
        write_examples(dir);
    }
}
