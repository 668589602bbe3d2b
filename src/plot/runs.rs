//! `successrl plot runs RUN… [--metric M]`: learning curves of any training runs, one
//! line per configuration. Runs whose `config.toml` and environment agree (they differ
//! only in their seed) form one group, drawn as the mean over its seeds with a ±1 sample
//! standard deviation band; groups are named by the config keys whose values differ
//! between them ([`crate::run_groups`]).

use super::line::{LinePlot, Series, line_plot};
use crate::error::{CliError, CliResult};
use crate::run_groups::{self, Flat};
use clap::Args;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_deep::config::Config;

#[derive(Args)]
pub struct RunsArgs {
    /// Run directories of `successrl train` (config.toml, run.json, metrics.csv), or
    /// folders searched recursively for them.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The metrics.csv column to plot against the step (any numeric one).
    #[arg(long, default_value = "eval_return")]
    metric: String,
    /// Output stem: writes STEM.png and STEM.svg (default figures/runs-METRIC).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The files that make a directory a run.
const RUN_FILES: [&str; 3] = ["config.toml", "run.json", "metrics.csv"];
/// The one text column of `metrics.csv`.
const PHASE: &str = "phase";

/// (step, value) pairs.
type Points = Vec<(f64, f64)>;

/// One run's curve of the chosen metric.
#[derive(Debug)]
struct Curve {
    dir: PathBuf,
    /// The config's keys and `env` (and `tasks` of a multitask run): the run's identity.
    identity: Flat,
    /// What tells this run from a copy of it.
    id: run_groups::RunId,
    /// (step, value) per evaluation, in file order.
    points: Points,
    /// The last step of the offline phase, if the run had one.
    offline_until: Option<f64>,
}

#[derive(Deserialize)]
struct RunFile {
    env: String,
    tasks: Option<Vec<String>>,
    seed: Option<u64>,
}

pub fn run(args: &RunsArgs) -> CliResult {
    let dirs = run_dirs(&args.runs).map_err(CliError)?;
    let curves = dirs
        .iter()
        .map(|d| read(d, &args.metric))
        .collect::<Result<Vec<_>, _>>()
        .map_err(CliError)?;
    // One rule with `report` for what is the same run ([`run_groups::RunId`]).
    let (curves, dropped) = run_groups::dedup(
        curves
            .into_iter()
            .map(|c| (c.id.clone(), c.dir.clone(), c))
            .collect(),
    );
    run_groups::note_duplicates(&dropped);
    let runs = curves.len();
    let offline_until = curves
        .iter()
        .filter_map(|c| c.offline_until)
        .fold(None, |m: Option<f64>, s| Some(m.map_or(s, |m| m.max(s))));
    let (groups, keys) = run_groups::group(
        curves
            .into_iter()
            .map(|c| (c.identity.clone(), c))
            .collect(),
    );
    let series: Vec<Series> = groups
        .iter()
        .map(|g| {
            let seeds = g.members.len();
            let name = if g.name.is_empty() {
                // One group: nothing tells it from another; its rule says what it is.
                run_groups::describe(&g.identity, &["agent.rule".to_string()])
            } else {
                g.name.clone()
            };
            let curves: Vec<&[(f64, f64)]> = g.members.iter().map(|c| &c.points[..]).collect();
            let (points, band) = mean_sd(&curves);
            Series {
                label: format!("{name} ({seeds} seed{})", if seeds == 1 { "" } else { "s" }),
                points,
                band: Some(band),
            }
        })
        .collect();
    let envs: Vec<&str> = groups
        .iter()
        .filter_map(|g| g.identity.get("env").map(String::as_str))
        .collect();
    let metric = &args.metric;
    let title = match envs.first() {
        Some(env) if envs.iter().all(|e| e == env) => {
            format!("{env}: {metric} (mean ± sd over seeds)")
        }
        _ => format!("{metric} (mean ± sd over seeds)"),
    };
    let stem = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("figures/runs-{metric}")));
    if let Some(parent) = stem.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent)
            .map_err(|e| CliError::new(format!("{}: {e}", parent.display())))?;
    }
    line_plot(
        &stem,
        &LinePlot {
            title: &title,
            x_label: "training step",
            y_label: metric,
            log_x: false,
            log_y: false,
            series: &series,
            shade_x: offline_until.map(|end| (0.0, end, "offline")),
        },
    )
    .map_err(CliError)?;
    let by = if keys.is_empty() {
        "one configuration".to_string()
    } else {
        format!("differing in {}", keys.join(", "))
    };
    println!("{runs} run(s), {} group(s) {by}:", groups.len());
    for (g, s) in groups.iter().zip(&series) {
        let dirs: Vec<String> = g
            .members
            .iter()
            .map(|c| c.dir.display().to_string())
            .collect();
        println!("  {}: {}", s.label, dirs.join(" "));
    }
    println!("wrote {}.png and .svg", stem.display());
    Ok(ExitCode::SUCCESS)
}

/// The run directories named by `paths`: each path is a run (it holds any of
/// [`RUN_FILES`]) or a folder searched recursively for runs (see [`run_groups::walk`]).
fn run_dirs(paths: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut found = Vec::new();
    for path in paths {
        if !path.is_dir() {
            return Err(format!("{}: not a directory", path.display()));
        }
        let before = found.len();
        walk(path, &mut found)?;
        if found.len() == before {
            return Err(format!(
                "{}: not a run directory (no config.toml/metrics.csv), and no runs under it",
                path.display()
            ));
        }
    }
    Ok(found)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), String> {
    run_groups::walk(dir, &mut |d| {
        let is_run = RUN_FILES.iter().any(|f| d.join(f).exists());
        if is_run {
            out.push(d.to_path_buf());
        }
        !is_run
    })
}

fn read(dir: &Path, metric: &str) -> Result<Curve, String> {
    for f in RUN_FILES {
        if !dir.join(f).is_file() {
            return Err(format!(
                "{}: not a run directory (no {f}; a run of `successrl train` has {})",
                dir.display(),
                RUN_FILES.join(", ")
            ));
        }
    }
    let text = |f: &str| {
        let path = dir.join(f);
        fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))
    };
    let config_path = dir.join("config.toml");
    let config = Config::parse(&text("config.toml")?, &config_path.display().to_string())?;
    let run_json = dir.join("run.json");
    let run: RunFile = serde_json::from_str(&text("run.json")?)
        .map_err(|e| format!("{}: {e}", run_json.display()))?;
    let mut identity = run_groups::flatten(&config);
    identity.insert("env".into(), run.env);
    if let Some(tasks) = run.tasks {
        identity.insert("tasks".into(), tasks.join(","));
    }
    let (points, offline_until) = metric_rows(&dir.join("metrics.csv"), metric)?;
    Ok(Curve {
        dir: dir.to_path_buf(),
        id: run_groups::RunId::new(dir, identity.clone(), run.seed),
        identity,
        points,
        offline_until,
    })
}

/// (step, value of `metric`) of every row of a `metrics.csv`, and the last offline step.
fn metric_rows(path: &Path, metric: &str) -> Result<(Points, Option<f64>), String> {
    let at = path.display();
    let mut reader = csv::Reader::from_path(path).map_err(|e| format!("{at}: {e}"))?;
    let headers = reader
        .headers()
        .map_err(|e| format!("{at}: line 1: {e}"))?
        .clone();
    let numeric: Vec<&str> = headers.iter().filter(|h| *h != PHASE).collect();
    let column = |name: &str| headers.iter().position(|h| h == name);
    let step = column("step").ok_or_else(|| format!("{at}: line 1: no `step` column"))?;
    let value = match column(metric) {
        Some(_) if metric == PHASE => None,
        found => found,
    }
    .ok_or_else(|| {
        format!(
            "--metric {metric}: not a numeric column of {at} (columns: {})",
            numeric.join(", ")
        )
    })?;
    let phase = column(PHASE);
    let (mut points, mut offline) = (Vec::new(), None);
    for record in reader.records() {
        let row = record.map_err(|e| match e.position() {
            Some(p) => format!("{at}: line {}: {e}", p.line()),
            None => format!("{at}: {e}"),
        })?;
        let line = row.position().map_or(0, |p| p.line());
        let num = |k: usize, name: &str| -> Result<f64, String> {
            let v = row.get(k).unwrap_or("");
            v.trim()
                .parse::<f64>()
                .map_err(|_| format!("{at}: line {line}: `{name}` is `{v}`, not a number"))
        };
        let s = num(step, "step")?;
        if !(s.is_finite() && s >= 0.0) {
            return Err(format!("{at}: line {line}: step {s} is not a step"));
        }
        points.push((s, num(value, metric)?));
        if phase.is_some_and(|k| row.get(k) == Some("offline")) {
            offline = Some(offline.map_or(s, |o: f64| o.max(s)));
        }
    }
    if points.is_empty() {
        return Err(format!("{at}: no evaluations (a header and no rows)"));
    }
    Ok((points, offline))
}

/// The mean over curves at every step any of them logged, and the band mean ± the sample
/// standard deviation (n − 1) over the curves with a finite value there (a single value
/// has no spread: its band is the mean). Non-finite values (a diverged run) are left out.
fn mean_sd(curves: &[&[(f64, f64)]]) -> (Points, Vec<(f64, f64, f64)>) {
    // Steps are whole numbers in metrics.csv: key them exactly.
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for c in curves {
        for &(s, v) in c.iter() {
            let values = at.entry(s as u64).or_default();
            if v.is_finite() {
                values.push(v);
            }
        }
    }
    let (mut points, mut band) = (Vec::new(), Vec::new());
    for (s, values) in at {
        if values.is_empty() {
            continue;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        let x = s as f64;
        points.push((x, mean));
        band.push((x, mean - sd, mean + sd));
    }
    (points, band)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sd_over_seeds_at_every_logged_step() {
        let a = [(100.0, 1.0), (200.0, 3.0)];
        let b = [(100.0, 3.0), (200.0, f64::NAN), (300.0, 5.0)];
        let (points, band) = mean_sd(&[&a, &b]);
        assert_eq!(points, [(100.0, 2.0), (200.0, 3.0), (300.0, 5.0)]);
        // sd of {1, 3} with n − 1 is √2; a lone value has no spread.
        let s = 2f64.sqrt();
        assert_eq!(band[0], (100.0, 2.0 - s, 2.0 + s));
        assert_eq!(band[1], (200.0, 3.0, 3.0));
        assert_eq!(band[2], (300.0, 5.0, 5.0));
    }

    #[test]
    fn metric_rows_name_the_file_and_line_of_damage() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        let write = |t: &str| fs::write(&path, t).unwrap();
        let at = path.display().to_string();
        write("step,phase,eval_return\n10,offline,1\n20,online,2\n");
        let (points, offline) = metric_rows(&path, "eval_return").unwrap();
        assert_eq!(points, [(10.0, 1.0), (20.0, 2.0)]);
        assert_eq!(offline, Some(10.0));
        write("step,phase,eval_return\n10,online,1\n20,online,abc\n");
        let e = metric_rows(&path, "eval_return").unwrap_err();
        assert!(e.contains(&at) && e.contains("line 3"), "{e}");
        write("step,phase,eval_return\n10,online,1\n20,online\n");
        let e = metric_rows(&path, "eval_return").unwrap_err();
        assert!(e.contains(&at) && e.contains("line 3"), "{e}");
        let e = metric_rows(&path, "loss").unwrap_err();
        assert!(
            e.contains("--metric loss") && e.contains("step, eval_return"),
            "{e}"
        );
        let e = metric_rows(&path, "phase").unwrap_err();
        assert!(e.contains("--metric phase"), "{e}");
        write("step,phase,eval_return\n");
        let e = metric_rows(&path, "eval_return").unwrap_err();
        assert!(e.contains(&at) && e.contains("no evaluations"), "{e}");
    }
}
