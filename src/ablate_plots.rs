//! The figures of `successrl ablate`: metrics against training steps, one line per rule
//! (mean over seeds, band from the smallest to the largest seed).

use crate::plot::{LinePlot, Series, line_plot};
use std::collections::{BTreeMap, BTreeSet};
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

/// Draws every figure from the tidy `results.csv` text into `out`: one figure per
/// family, metric and setting of the non-rule axes (step size, sampling, approximator;
/// only the axes that vary appear in the file name), one line per rule.
pub fn plot_results(csv: &str, out: &Path) -> Result<Vec<String>, String> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or(format!("results.csv has no column {name}"))
    };
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let (family, step) = (col("family")?, col("step")?);
    let facets = ["lr", "sampling", "approximation"]
        .into_iter()
        .map(col)
        .collect::<Result<Vec<_>, _>>()?;
    // Only the axes with more than one value name the figures.
    let varying: Vec<(usize, &str)> = facets
        .iter()
        .zip(["lr=", "", ""])
        .filter(|(c, _)| rows.iter().map(|r| r[**c]).collect::<BTreeSet<_>>().len() > 1)
        .map(|(c, prefix)| (*c, prefix))
        .collect();
    let series_label = |r: &[&str]| -> Result<String, String> {
        let (rule, bins, sigma, nu) = (
            r[col("rule")?],
            r[col("bins")?],
            r[col("sigma_ratio")?],
            r[col("nu_floor")?],
        );
        Ok(match rule {
            "hl-gauss" => format!("{rule} K={bins} σ/w={sigma}"),
            "c51" | "two-hot" => format!("{rule} K={bins}"),
            "psplus-beta" => format!("{rule} ν_floor={nu}"),
            _ => rule.to_string(),
        })
    };
    // (figure stem, title) → series label → step → values over seeds
    type Groups = BTreeMap<(String, String), BTreeMap<String, BTreeMap<u64, Vec<f64>>>>;
    let mut written = Vec::new();
    for (metric, axis, log_y) in METRICS {
        let m = col(metric)?;
        let mut groups: Groups = BTreeMap::new();
        for r in &rows {
            let value: f64 = r[m].parse().unwrap_or(f64::NAN);
            if !value.is_finite() {
                continue;
            }
            let x: u64 = r[step]
                .parse()
                .map_err(|_| format!("results.csv: bad step '{}'", r[step]))?;
            let setting: Vec<String> = varying
                .iter()
                .map(|(c, prefix)| format!("{prefix}{}", r[*c]))
                .collect();
            let stem = [r[family].to_string()]
                .into_iter()
                .chain(setting.clone())
                .chain([metric.to_string()])
                .collect::<Vec<_>>()
                .join("-");
            let title = if setting.is_empty() {
                format!("{}: {metric}", r[family])
            } else {
                format!("{} ({}): {metric}", r[family], setting.join(", "))
            };
            groups
                .entry((stem, title))
                .or_default()
                .entry(series_label(r)?)
                .or_default()
                .entry(x)
                .or_default()
                .push(value);
        }
        for ((stem, title), by_label) in groups {
            let series: Vec<Series> = by_label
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
                        label: name,
                        points: stats.iter().map(|s| (s.0, s.1)).collect(),
                        band: Some(stats.iter().map(|s| (s.0, s.2, s.3)).collect()),
                    }
                })
                .collect();
            let has_positive = series.iter().any(|s| s.points.iter().any(|p| p.1 > 0.0));
            let path = out.join(stem.replace(['/', ' ', '=', ':'], "_"));
            line_plot(
                &path,
                &LinePlot {
                    title: &title,
                    x_label: "critic updates",
                    y_label: axis,
                    log_x: false,
                    log_y: log_y && has_positive,
                    series: &series,
                    shade_x: None,
                },
            )?;
            written.push(path.display().to_string());
        }
    }
    Ok(written)
}
