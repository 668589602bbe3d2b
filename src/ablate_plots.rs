//! The figures of `successrl ablate`: for every family and metric, the metric against
//! training steps, one line per rule/hyper-parameter label (mean over seeds, band from
//! the smallest to the largest seed).

use crate::plot::{LinePlot, Series, line_plot};
use std::collections::BTreeMap;
use std::path::Path;

/// `(column, axis label, log scale)` of each plotted metric.
const METRICS: [(&str, &str, bool); 5] = [
    ("value_error", "value RMSE vs exact Q^π (value units)", true),
    (
        "calibration_error",
        "calibration error of P(s⁺|s,a) (ECE)",
        true,
    ),
    ("regret", "regret V* − V^π' (mean over states)", false),
    ("loss", "training loss (mean since last checkpoint)", true),
    (
        "floor_fraction",
        "fraction of β targets with ν* at the floor",
        false,
    ),
];

/// Draws every figure from the tidy `results.csv` text into `out`.
pub fn plot_results(csv: &str, out: &Path) -> Result<Vec<String>, String> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or(format!("results.csv has no column {name}"))
    };
    let (family, label, step) = (col("family")?, col("label")?, col("step")?);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let mut written = Vec::new();
    let families: Vec<&str> = rows
        .iter()
        .map(|r| r[family])
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    for fam in families {
        for (metric, axis, log_y) in METRICS {
            let m = col(metric)?;
            // label → step → values over seeds
            let mut grouped: BTreeMap<&str, BTreeMap<u64, Vec<f64>>> = BTreeMap::new();
            for r in rows.iter().filter(|r| r[family] == fam) {
                let value: f64 = r[m].parse().unwrap_or(f64::NAN);
                let x: u64 = r[step]
                    .parse()
                    .map_err(|_| format!("results.csv: bad step '{}'", r[step]))?;
                if value.is_finite() {
                    grouped
                        .entry(r[label])
                        .or_default()
                        .entry(x)
                        .or_default()
                        .push(value);
                }
            }
            if grouped.is_empty() {
                continue;
            }
            let series: Vec<Series> = grouped
                .into_iter()
                .map(|(name, by_step)| {
                    let stats: Vec<(f64, f64, f64, f64)> = by_step
                        .into_iter()
                        .map(|(x, v)| {
                            let mean = v.iter().sum::<f64>() / v.len() as f64;
                            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
                            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                            (x as f64, mean, lo, hi)
                        })
                        .collect();
                    Series {
                        label: name.to_string(),
                        points: stats.iter().map(|s| (s.0, s.1)).collect(),
                        band: Some(stats.iter().map(|s| (s.0, s.2, s.3)).collect()),
                    }
                })
                .collect();
            let has_positive = series.iter().any(|s| s.points.iter().any(|p| p.1 > 0.0));
            let title = format!("{fam}: {metric}");
            let stem = out.join(format!("{fam}-{metric}"));
            line_plot(
                &stem,
                &LinePlot {
                    title: &title,
                    x_label: "critic updates",
                    y_label: axis,
                    log_x: false,
                    log_y: log_y && has_positive,
                    series: &series,
                },
            )?;
            written.push(stem.display().to_string());
        }
    }
    Ok(written)
}
