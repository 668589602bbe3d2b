//! The figures of `successrl ablate`: metrics against training steps, one line per rule
//! (mean over seeds, band from the smallest to the largest seed).

use super::line::{LinePlot, Series, line_plot};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// `(column, title name, axis label, log scale)` of each plotted metric.
const METRICS: [(&str, &str, &str, bool); 5] = [
    (
        "value_error",
        "value error",
        "value RMSE vs exact Q^π (value units)",
        true,
    ),
    (
        "calibration_error",
        "calibration error",
        "calibration error of P(s⁺|s,a) (ECE)",
        true,
    ),
    (
        "regret",
        "regret",
        "regret V* − V^π' (mean over states)",
        false,
    ),
    (
        "loss",
        "training loss",
        "training loss (mean since last checkpoint)",
        true,
    ),
    (
        "floor_fraction",
        "β targets at the ν floor",
        "fraction of β targets with ν* at the floor",
        false,
    ),
];

/// A setting of a non-rule axis as a title names it: `learning rate 0.1`,
/// `behaviour sampling`, `linear, 16 features`, `MLP, 16 features, 32 hidden`.
fn setting_name(column: &str, value: &str) -> String {
    match column {
        "lr" => format!("learning rate {value}"),
        "sampling" => format!("{value} sampling"),
        "approximation" => {
            let parts: Vec<&str> = value.split('-').collect();
            let num = |p: &str, prefix: char| p.strip_prefix(prefix).map(str::to_string);
            match parts.as_slice() {
                ["linear", d] if num(d, 'd').is_some() => {
                    format!("linear, {} features", &d[1..])
                }
                ["mlp", d, h] if num(d, 'd').is_some() && num(h, 'h').is_some() => {
                    format!("MLP, {} features, {} hidden", &d[1..], &h[1..])
                }
                _ => value.to_string(),
            }
        }
        _ => format!("{column} {value}"),
    }
}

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
        .zip(["lr", "sampling", "approximation"])
        .filter(|(c, _)| rows.iter().map(|r| r[**c]).collect::<BTreeSet<_>>().len() > 1)
        .map(|(c, name)| (*c, name))
        .collect();
    let series_label = |r: &[&str]| -> Result<String, String> {
        let (rule, bins, sigma, nu) = (
            r[col("rule")?],
            r[col("bins")?],
            r[col("sigma_ratio")?],
            r[col("nu_floor")?],
        );
        Ok(match rule {
            "hl-gauss" => format!("{rule}, {bins} bins, σ / bin width {sigma}"),
            "c51" | "two-hot" => format!("{rule}, {bins} bins"),
            "psplus-beta" => format!("{rule}, ν floor {nu}"),
            _ => rule.to_string(),
        })
    };
    // (figure stem, title) → series label → step → values over seeds
    type Groups = BTreeMap<(String, String), BTreeMap<String, BTreeMap<u64, Vec<f64>>>>;
    let mut written = Vec::new();
    for (metric, metric_name, axis, log_y) in METRICS {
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
            // File names keep the raw keys (`lr=0.1`); titles read as words.
            let stem = [r[family].to_string()]
                .into_iter()
                .chain(varying.iter().map(|(c, name)| match *name {
                    "lr" => format!("lr={}", r[*c]),
                    _ => r[*c].to_string(),
                }))
                .chain([metric.to_string()])
                .collect::<Vec<_>>()
                .join("-");
            let setting: Vec<String> = varying
                .iter()
                .map(|(c, name)| setting_name(name, r[*c]))
                .collect();
            let title = if setting.is_empty() {
                format!("{}: {metric_name}", r[family])
            } else {
                format!("{} ({}): {metric_name}", r[family], setting.join("; "))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn titles_and_legends_name_settings_in_words() {
        assert_eq!(setting_name("lr", "0.1"), "learning rate 0.1");
        assert_eq!(setting_name("sampling", "behaviour"), "behaviour sampling");
        assert_eq!(
            setting_name("approximation", "linear-d16"),
            "linear, 16 features"
        );
        assert_eq!(
            setting_name("approximation", "mlp-d16-h32"),
            "MLP, 16 features, 32 hidden"
        );
        assert_eq!(setting_name("approximation", "tabular"), "tabular");
        let dir = tempfile::tempdir().unwrap();
        let header = "family,rule,label,lr,sampling,bins,sigma_ratio,nu_floor,mode,\
approximation,seed,step,value_error,calibration_error,regret,loss,floor_fraction,wall_s";
        let row = |rule: &str, lr: &str, step: u32| {
            format!(
                "g,{rule},x,{lr},generative,51,0.75,4,evaluation,linear-d16,0,{step},\
1,0.5,0.2,0.1,0.3,0.01"
            )
        };
        let rows: Vec<String> = ["hl-gauss", "psplus-beta"]
            .iter()
            .flat_map(|r| ["0.1", "0.3"].map(|lr| (r, lr)))
            .flat_map(|(r, lr)| [1, 2].map(|s| row(r, lr, s)))
            .collect();
        let csv = format!("{header}\n{}\n", rows.join("\n"));
        let written = plot_results(&csv, dir.path()).unwrap();
        let regret = written
            .iter()
            .find(|w| w.ends_with("g-lr_0.1-regret"))
            .unwrap_or_else(|| panic!("{written:?}"));
        let svg = std::fs::read_to_string(format!("{regret}.svg")).unwrap();
        for text in [
            "g (learning rate 0.1): regret",
            "hl-gauss, 51 bins, σ / bin width 0.75",
            "psplus-beta, ν floor 4",
        ] {
            assert!(svg.contains(text), "{regret}.svg lacks {text:?}");
        }
        assert!(!svg.contains("lr=0.1"), "a raw key in {regret}.svg");
    }
}
