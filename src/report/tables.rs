//! Tables in the layout of the paper's Tables 4–6 (rows: tasks and Total; columns:
//! agents; cells: mean and bracketed 95% interval; bold: within 95% of the row
//! maximum), as Markdown, CSV and LaTeX.

use super::stats::Interval;
use std::fmt::Write;

#[derive(Clone, Debug)]
pub struct Table {
    pub title: String,
    /// Bold the cells within 95% of the row maximum (a higher score is better); off for
    /// tables where it is not, such as a critic's bias.
    pub bold_max: bool,
    pub agents: Vec<String>,
    /// (row label, one cell per agent; `None` where the agent has no runs).
    pub rows: Vec<(String, Vec<Option<Cell>>)>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    pub mean: f64,
    /// Absent for single-run cells shown without an interval (MT80).
    pub ci: Option<(f64, f64)>,
}

impl From<Interval> for Cell {
    fn from(i: Interval) -> Self {
        Self {
            mean: i.mean,
            ci: Some((i.lo, i.hi)),
        }
    }
}

/// Cells within 95% of the row maximum (for a negative maximum: within 5% of its size).
fn bold(row: &[Option<Cell>]) -> Vec<bool> {
    let max = row
        .iter()
        .flatten()
        .map(|c| c.mean)
        .fold(f64::NEG_INFINITY, f64::max);
    row.iter()
        .map(|c| c.is_some_and(|c| c.mean >= max - 0.05 * max.abs()))
        .collect()
}

/// An interval bound as the paper prints them (whole numbers, one decimal below 10),
/// rounded outward: the lower bound down, the upper up, so that the printed interval
/// holds the interval it stands for (nearest rounding printed `73.6 [74,74]` for a
/// single seed's 73.6). The slack keeps a bound that is a printed number up to float
/// noise (`73.000000000001`) from moving a whole step.
fn bound(v: f64, upper: bool) -> String {
    let decimals = usize::from(v.abs() < 10.0 && v.fract().abs() > 1e-9);
    let scale = 10f64.powi(decimals as i32);
    const SLACK: f64 = 1e-9;
    let scaled = match upper {
        true => (v * scale - SLACK).ceil(),
        false => (v * scale + SLACK).floor(),
    };
    // `+ 0.0` prints −0 as 0.
    format!("{:.*}", decimals, scaled / scale + 0.0)
}

fn text(c: &Cell) -> String {
    match c.ci {
        Some((lo, hi)) => format!("{:.1} [{},{}]", c.mean, bound(lo, false), bound(hi, true)),
        None => format!("{:.1}", c.mean),
    }
}

impl Table {
    /// The first cell whose mean or bound is not a finite number, described (row, agent,
    /// value), or `None`: such a table would print `inf [NaN, NaN]`.
    pub fn non_finite(&self) -> Option<String> {
        for (label, row) in &self.rows {
            for (agent, c) in self.agents.iter().zip(row) {
                let Some(c) = c else { continue };
                let (lo, hi) = c.ci.unwrap_or((c.mean, c.mean));
                let bad = [("mean", c.mean), ("lower bound", lo), ("upper bound", hi)]
                    .into_iter()
                    .find(|(_, v)| !v.is_finite());
                if let Some((what, v)) = bad {
                    return Some(format!(
                        "row `{label}`, agent `{agent}`: the {what} is {v}, not a finite \
                         number; some run's scores overflow or are damaged"
                    ));
                }
            }
        }
        None
    }

    fn marks(&self, row: &[Option<Cell>]) -> Vec<bool> {
        match self.bold_max {
            true => bold(row),
            false => vec![false; row.len()],
        }
    }

    pub fn markdown(&self) -> String {
        let mut out = format!(
            "**{}**\n\n| | {} |\n|---|",
            self.title,
            self.agents.join(" | ")
        );
        out.push_str(&"---|".repeat(self.agents.len()));
        out.push('\n');
        for (label, row) in &self.rows {
            let marks = self.marks(row);
            let cells: Vec<String> = row
                .iter()
                .zip(marks)
                .map(|(c, b)| match c {
                    None => "–".into(),
                    Some(c) if b => format!("**{}**", text(c)),
                    Some(c) => text(c),
                })
                .collect();
            let label = if label == "Total" { "**Total**" } else { label };
            let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
        }
        out
    }

    pub fn csv(&self) -> String {
        let mut out = String::from("row,agent,mean,lo,hi,bold\n");
        for (label, row) in &self.rows {
            for ((agent, c), b) in self.agents.iter().zip(row).zip(self.marks(row)) {
                if let Some(c) = c {
                    let (lo, hi) = c.ci.map_or((String::new(), String::new()), |(l, h)| {
                        (l.to_string(), h.to_string())
                    });
                    let _ = writeln!(
                        out,
                        "{},{},{},{lo},{hi},{b}",
                        quote(label),
                        quote(agent),
                        c.mean
                    );
                }
            }
        }
        out
    }

    pub fn latex(&self) -> String {
        let esc = |s: &str| {
            s.replace('⁺', "$^+$")
                .replace('β', "$\\beta$")
                .replace('ν', "$\\nu$")
                .replace('†', "$^\\dagger$")
                .replace('_', "\\_")
                .replace('%', "\\%")
        };
        let mut out = format!(
            "% {}\n\\begin{{tabular}}{{l{}}}\n\\toprule\n & {} \\\\\n\\midrule\n",
            self.title,
            "c".repeat(self.agents.len()),
            self.agents
                .iter()
                .map(|a| esc(a))
                .collect::<Vec<_>>()
                .join(" & ")
        );
        for (label, row) in &self.rows {
            if label == "Total" {
                out.push_str("\\midrule\n");
            }
            let cells: Vec<String> = row
                .iter()
                .zip(self.marks(row))
                .map(|(c, b)| match c {
                    None => "--".into(),
                    Some(c) if b => format!("\\textbf{{{}}}", text(c)),
                    Some(c) => text(c),
                })
                .collect();
            let _ = writeln!(out, "{} & {} \\\\", esc(label), cells.join(" & "));
        }
        out.push_str("\\bottomrule\n\\end{tabular}\n");
        out
    }
}

fn quote(s: &str) -> String {
    if s.contains([',', '"']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        let c = |m: f64, lo: f64, hi: f64| {
            Some(Cell {
                mean: m,
                ci: Some((lo, hi)),
            })
        };
        Table {
            bold_max: true,
            title: "T".into(),
            agents: vec!["TD".into(), "Ps⁺".into(), "C, 51".into()],
            rows: vec![
                (
                    "a".into(),
                    vec![c(96.0, 90.0, 99.0), c(100.0, 99.0, 100.0), None],
                ),
                (
                    "Total".into(),
                    vec![
                        c(-3.0, -4.0, -2.0),
                        c(-2.9, -3.5, -2.5),
                        c(-10.0, -12.0, -8.0),
                    ],
                ),
            ],
        }
    }

    #[test]
    fn bold_marks_cells_within_95_percent_of_the_row_maximum() {
        let md = table().markdown();
        assert!(
            md.contains("| a | **96.0 [90,99]** | **100.0 [99,100]** | – |"),
            "{md}"
        );
        // Negative maximum −2.9: within 5% of its size means ≥ −3.045.
        assert!(
            md.contains("| **Total** | **-3.0 [-4,-2]** | **-2.9 [-3.5,-2.5]** | -10.0 [-12,-8] |"),
            "{md}"
        );
    }

    /// Bounds round outward at the printed precision: the printed interval holds the
    /// exact one (and the mean where the exact one does), printed numbers stay as they are.
    #[test]
    fn interval_bounds_round_outward() {
        let cell = |mean: f64, lo: f64, hi: f64| {
            text(&Cell {
                mean,
                ci: Some((lo, hi)),
            })
        };
        assert_eq!(cell(73.6, 73.6, 73.6), "73.6 [73,74]");
        assert_eq!(cell(50.0, 49.2, 50.8), "50.0 [49,51]");
        assert_eq!(cell(5.0, 4.26, 5.74), "5.0 [4.2,5.8]");
        assert_eq!(cell(-3.0, -3.25, -2.75), "-3.0 [-3.3,-2.7]");
        assert_eq!(cell(-0.01, -0.04, -0.001), "-0.0 [-0.1,0.0]");
        // Printed numbers, with float noise either way, stay.
        assert_eq!(cell(73.0, 73.000000000001, 80.0 - 1e-12), "73.0 [73,80]");
        assert_eq!(cell(2.0, 1.5 + 1e-13, 2.5 - 1e-13), "2.0 [1.5,2.5]");
        // Whatever the values, the printed bounds hold the exact ones.
        for i in 0..2000 {
            let x = (i as f64 * 0.731).sin() * 10f64.powi(i % 4);
            let (lo, hi) = (x - 0.013 * (i % 7) as f64, x + 0.017 * (i % 5) as f64);
            let low: f64 = bound(lo, false).parse().unwrap();
            let high: f64 = bound(hi, true).parse().unwrap();
            assert!(
                low <= lo + 1e-9 && high >= hi - 1e-9,
                "{lo} {hi}: {low} {high}"
            );
        }
    }

    #[test]
    fn csv_quotes_and_latex_escapes() {
        let t = table();
        let csv = t.csv();
        assert!(csv.contains("Total,\"C, 51\",-10,-12,-8,false"), "{csv}");
        assert!(csv.contains("Total,Ps⁺,-2.9,-3.5,-2.5,true"), "{csv}");
        let tex = t.latex();
        assert!(
            tex.contains("Ps$^+$") && tex.contains("\\textbf{100.0 [99,100]}"),
            "{tex}"
        );
        assert!(tex.contains("\\midrule\nTotal"), "{tex}");
    }
}
