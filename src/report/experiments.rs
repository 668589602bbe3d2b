//! The embedded experiments' tables and figures, beside the paper's: a task posed at
//! several reward scales (the rows of one suite: return and calibration bias per scale,
//! bias over training), and online multitask sets (each task's normalised score and its
//! share of the critic's gradient).

use super::runs::Agent;
use super::stats::{normalise, stratified_bootstrap};
use super::tables::Table;
use super::{ReportArgs, Suite, rows};
use crate::plot::bars::{Bar, BarPanel, bar_panels};
use crate::plot::line::{LinePlot, Series, line_plot};
use std::collections::BTreeMap;
use std::path::Path;

type Scores = BTreeMap<(String, Agent), Vec<f64>>;

/// A multitask suite's tables: each task of the set normalised by its best run, and each
/// task's share of the critic's gradient (`(file suffix, table)`).
pub fn tables(suite: &Suite, args: &ReportArgs) -> Result<Vec<(String, Table)>, String> {
    let mut out = Vec::new();
    if suite.set_returns.is_empty() || suite.name != "native" {
        return Ok(out);
    }
    let labels: Vec<String> = suite.agents.iter().map(|a| a.label.clone()).collect();
    out.push((
        "-task-scores".to_string(),
        Table {
            bold_max: true,
            title: format!(
                "{}: each task's final return normalised by its best run (the task's \
                 reward floor = 0, best = 100), mean over seeds with 95% bootstrap CIs; the \
                 last row weighs the tasks equally",
                suite.name
            ),
            agents: labels.clone(),
            rows: rows(
                &normalised_set_returns(suite)?,
                &suite.set_tasks,
                &suite.agents,
                "Mean",
                args,
            ),
        },
    ));
    if !suite.set_bias.is_empty() {
        out.push((
            "-task-calibration-bias".to_string(),
            Table {
                bold_max: false,
                title: format!(
                    "{}: the critic's bias on stochastic-actor rollouts at the last \
                     evaluation, each task in its own bounds (success-probability points; a \
                     value critic's V read through Theorem 4.4; > 0 over-estimates), mean \
                     over seeds with 95% bootstrap CIs",
                    suite.name
                ),
                agents: labels.clone(),
                rows: rows(
                    &suite.set_bias,
                    &suite.set_tasks,
                    &suite.agents,
                    "Mean",
                    args,
                ),
            },
        ));
    }
    if !suite.gradient_shares.is_empty() {
        out.push((
            "-gradient-share".to_string(),
            Table {
                bold_max: false,
                title: format!(
                    "{}: each task's share of the critic's gradient norm at the last \
                     evaluation (%, the same rows from every task), mean over seeds with 95% \
                     bootstrap CIs",
                    suite.name
                ),
                agents: labels,
                rows: rows(
                    &percent(&suite.gradient_shares),
                    &suite.set_tasks,
                    &suite.agents,
                    "Sum",
                    args,
                )
                .into_iter()
                .filter(|(label, _)| label != "Sum")
                .collect(),
            },
        ));
    }
    Ok(out)
}

/// Writes the experiments' figures the suites allow; (file name, caption) of each.
pub fn figures(
    suites: &[Suite],
    out: &Path,
    args: &ReportArgs,
) -> Result<Vec<(String, String)>, String> {
    let mut made = Vec::new();
    for s in suites {
        let name = &s.name;
        let mut bars = |what: &str, scores: &Scores, tasks: &[String], x: Axis, caption: &str| {
            let stem = format!("figure-{name}-{what}");
            bar_panels(&out.join(&stem), &panels(s, scores, tasks, x, args))?;
            made.push((format!("{stem}.png"), format!("{name}: {caption}")));
            Ok::<(), String>(())
        };
        if s.tasks.len() > 1 && s.set_returns.is_empty() {
            bars(
                "return",
                &s.finals,
                &s.tasks,
                (Some(100.0), "normalised return"),
                "final return normalised per task (best run = 100), per task, 95% CIs over seeds",
            )?;
            if !s.bias.is_empty() {
                bars(
                    "calibration-bias",
                    &s.bias,
                    &s.tasks,
                    (None, "bias (success-probability points)"),
                    "the critic's final bias on its own rollouts in success-probability points (> 0 over-estimates), per task, 95% CIs over seeds",
                )?;
            }
        }
        if !s.set_returns.is_empty() && name == "native" {
            bars(
                "task-scores",
                &normalised_set_returns(s)?,
                &s.set_tasks,
                (Some(100.0), "normalised return"),
                "one multitask agent, each task's final return normalised by its best run, 95% CIs over seeds",
            )?;
            if !s.gradient_shares.is_empty() {
                bars(
                    "gradient-share",
                    &percent(&s.gradient_shares),
                    &s.set_tasks,
                    (Some(100.0), "% of the critic's gradient"),
                    "each task's share of the critic's gradient norm at the last evaluation (equal rows per task), 95% CIs over seeds",
                )?;
            }
        }
        for task in &s.tasks {
            let series = bias_series(s, task, args);
            if series.is_empty() {
                continue;
            }
            let stem = format!("figure-{name}-bias-over-training-{}", file_safe(task));
            let title = format!("critic bias over training, {task}");
            // The plotted numbers, for readers (and the notebooks' checks).
            let mut csv = String::from("agent,step,mean,lo,hi\n");
            for series in &series {
                let band = series.band.as_deref().unwrap_or_default();
                for (&(x, mean), &(_, lo, hi)) in series.points.iter().zip(band) {
                    csv.push_str(&format!("{},{x},{mean},{lo},{hi}\n", series.label));
                }
            }
            let path = out.join(format!("{stem}.csv"));
            std::fs::write(&path, csv).map_err(|e| format!("{}: {e}", path.display()))?;
            line_plot(
                &out.join(&stem),
                &LinePlot {
                    title: &title,
                    x_label: "training step",
                    y_label: "bias (success-probability points)",
                    log_x: false,
                    log_y: false,
                    series: &series,
                    shade_x: None,
                },
            )?;
            made.push((
                format!("{stem}.png"),
                format!("{task}: the critic's bias on stochastic-actor rollouts after each evaluation, success-probability points, mean and 95% CI over seeds"),
            ));
        }
    }
    Ok(made)
}

/// A bar figure's x axis: the value it reaches at least (the same scale in every panel)
/// and its label.
type Axis<'a> = (Option<f64>, &'a str);

/// One panel per task, one bar per agent (mean over seeds, 95% bootstrap CI).
fn panels(
    s: &Suite,
    scores: &Scores,
    tasks: &[String],
    (x_max, x_label): Axis,
    args: &ReportArgs,
) -> Vec<BarPanel> {
    tasks
        .iter()
        .map(|task| BarPanel {
            title: task.clone(),
            x_label: x_label.to_string(),
            bars: s
                .agents
                .iter()
                .filter_map(|a| {
                    let seeds = scores.get(&(task.clone(), a.clone()))?;
                    let i = stratified_bootstrap(
                        &[(task.as_str(), seeds.as_slice())],
                        args.resamples,
                        args.seed,
                    );
                    Some(Bar {
                        label: a.label.clone(),
                        value: i.mean,
                        lo: i.lo,
                        hi: i.hi,
                    })
                })
                .collect(),
            references: Vec::new(),
            x_max,
        })
        .filter(|p| !p.bars.is_empty())
        .collect()
}

/// Each set task's per-seed returns normalised over all agents' runs of it (Appendix
/// A.1: the best run = 100, the task's reward floor × episode length = 0).
fn normalised_set_returns(s: &Suite) -> Result<Scores, String> {
    let mut out = Scores::new();
    for task in &s.set_tasks {
        let spec = successrl_deep::env::describe(task)?;
        let floor = spec.reward_range.lo.min(0.0) * spec.max_episode_steps as f64;
        let keys: Vec<&(String, Agent)> = s.set_returns.keys().filter(|k| &k.0 == task).collect();
        let flat: Vec<f64> = keys
            .iter()
            .flat_map(|k| s.set_returns[*k].clone())
            .collect();
        let mut normalised = normalise(&flat, floor).into_iter();
        for k in keys {
            let n = s.set_returns[k].len();
            out.insert((*k).clone(), normalised.by_ref().take(n).collect());
        }
    }
    Ok(out)
}

fn percent(scores: &Scores) -> Scores {
    scores
        .iter()
        .map(|(k, v)| (k.clone(), v.iter().map(|x| 100.0 * x).collect()))
        .collect()
}

/// Each agent's pooled bias after each evaluation on `task`: mean and 95% CI over seeds
/// at the steps every seed recorded.
fn bias_series(s: &Suite, task: &str, args: &ReportArgs) -> Vec<Series> {
    s.agents
        .iter()
        .filter_map(|a| {
            let seeds = s.bias_curves.get(&(task.to_string(), a.clone()))?;
            let steps: Vec<usize> = seeds[0]
                .iter()
                .map(|p| p.0)
                .filter(|st| seeds.iter().all(|c| c.iter().any(|p| p.0 == *st)))
                .collect();
            let (mut points, mut band) = (Vec::new(), Vec::new());
            for st in steps {
                let at: Vec<f64> = seeds
                    .iter()
                    .map(|c| c.iter().find(|p| p.0 == st).expect("common step").1)
                    .collect();
                let i = stratified_bootstrap(&[(task, at.as_slice())], args.resamples, args.seed);
                points.push((st as f64, i.mean));
                band.push((st as f64, i.lo, i.hi));
            }
            Some(Series {
                label: a.label.clone(),
                points,
                band: Some(band),
            })
        })
        .collect()
}

/// A task name as part of a file name (a multitask set's commas become `+`).
fn file_safe(task: &str) -> String {
    task.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '+'
            }
        })
        .collect()
}
