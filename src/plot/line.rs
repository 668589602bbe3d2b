//! Line plots: points with optional shaded bands, one colour per series, the legend in
//! the emptiest corner; linear or log axes.

use super::{
    DrawResult, Figure, LABEL, PALETTE, TICK, TITLE, extent, font, linear_ticks, output, padded,
    save, tick,
};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::path::Path;

const LINE_SIZE: (u32, u32) = (1200, 800);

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

#[cfg(test)]
mod tests {
    use super::super::png_size;
    use super::*;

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

    fn write_examples(dir: &Path) -> std::path::PathBuf {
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
        lines
    }

    #[test]
    fn line_plot_writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let lines = write_examples(dir.path());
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
    }

    #[test]
    fn line_plot_log_axes_and_constant_series() {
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
    fn line_plot_bad_input_is_an_error_naming_the_path() {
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
        let missing = dir.path().join("no/such/dir/fig");
        let series = curves();
        let err = line_plot(&missing, &plot(&series)).unwrap_err();
        assert!(err.contains(&missing.display().to_string()), "{err}");
        assert!(!std::fs::exists(output(&stem, "png")).unwrap());
    }

    /// Writes the examples to /tmp/successrl-plots for a look by eye.
    #[test]
    #[ignore]
    fn line_plot_examples_to_tmp() {
        let dir = Path::new("/tmp/successrl-plots");
        std::fs::create_dir_all(dir).unwrap();
        write_examples(dir);
    }
}
