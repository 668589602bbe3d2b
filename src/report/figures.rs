//! Figures 2–4 of the paper from scored runs (PNG and SVG via plotters).

use super::paper::{self, MT80_BASELINES};
use super::runs::Agent;
use super::stats::stratified_bootstrap;
use super::{Suite, aggregate};
use crate::plot::bars::{Bar, BarPanel, bar_panels};
use crate::plot::line::{LinePlot, Series, line_plot};
use std::path::Path;

/// Writes every figure the suites allow; returns (file name, caption) of each.
pub fn all(
    suites: &[Suite],
    out: &Path,
    resamples: usize,
    seed: u64,
) -> Result<Vec<(String, String)>, String> {
    let mut made = Vec::new();
    let panels: Vec<BarPanel> = suites
        .iter()
        .map(|s| final_panel(s, resamples, seed))
        .collect();
    bar_panels(&out.join("figure2"), &panels)?;
    made.push((
        "figure2.png".into(),
        "Figure 2: final performance per suite (normalised score / 100, 95% task-stratified bootstrap CIs)".into(),
    ));
    bar_panels(&out.join("figure2-paper"), &paper_panels()?)?;
    made.push((
        "figure2-paper.png".into(),
        "Figure 2 as published (the paper's Total rows), for comparison".into(),
    ));
    for s in suites.iter().filter(|s| s.steps.len() > 1) {
        let name = format!("figure3-{}", s.name);
        curves(
            s,
            &s.agents,
            &out.join(&name),
            &format!("Figure 3: training curves, {}", s.name),
            resamples,
            seed,
        )?;
        made.push((
            format!("{name}.png"),
            format!(
                "Figure 3: normalised training curves on {} (mean over tasks, 95% CI bands{})",
                s.name,
                if s.offline_until.is_some() {
                    "; grey: offline phase"
                } else {
                    ""
                }
            ),
        ));
    }
    if let Some(s) = suites
        .iter()
        .find(|s| s.agents.iter().any(Agent::is_beta_kl))
    {
        let chosen: Vec<Agent> = s
            .agents
            .iter()
            .filter(|a| a.is_beta_kl() || a.is_psplus())
            .cloned()
            .collect();
        curves(
            s,
            &chosen,
            &out.join("figure4"),
            &format!("Figure 4: β-KL floors vs Ps⁺, {}", s.name),
            resamples,
            seed,
        )?;
        made.push((
            "figure4.png".into(),
            format!(
                "Figure 4: the β-KL critic at its ν floors beside Ps⁺ on {}",
                s.name
            ),
        ));
    }
    Ok(made)
}

fn final_panel(s: &Suite, resamples: usize, seed: u64) -> BarPanel {
    let bars = s
        .agents
        .iter()
        .filter_map(|a| {
            let i = aggregate(&s.finals, &s.tasks, a, resamples, seed)?;
            Some(Bar {
                label: a.label.clone(),
                value: i.mean / 100.0,
                lo: i.lo / 100.0,
                hi: i.hi / 100.0,
            })
        })
        .collect();
    let references = baselines(&s.name);
    BarPanel {
        title: format!(
            "{} ({} task{})",
            s.name,
            s.tasks.len(),
            if s.tasks.len() == 1 { "" } else { "s" }
        ),
        x_label: "normalised score".into(),
        bars,
        references,
        x_max: None,
    }
}

/// The dashed external baselines of a suite's Figure 2 panel (MT80 only), scaled to [0, 1].
fn baselines(suite: &str) -> Vec<(String, f64)> {
    if suite != "mt80" {
        return Vec::new();
    }
    MT80_BASELINES
        .iter()
        .map(|(l, v)| (l.to_string(), v / 100.0))
        .collect()
}

fn paper_panels() -> Result<Vec<BarPanel>, String> {
    let suites = [
        ("d4rl", "D4RL (paper)"),
        ("exorl", "ExORL (paper)"),
        ("mt80", "MT80 (paper)"),
    ];
    suites
        .iter()
        .map(|(suite, title)| {
            let t = paper::table(suite)?.ok_or_else(|| format!("paper.toml: no {suite} table"))?;
            let total = &t.rows.last().expect("a Total row").1;
            let bars = t
                .agents
                .iter()
                .zip(total)
                .filter(|(a, _)| !a.ends_with('†'))
                .filter_map(|(a, c)| {
                    let c = (*c)?;
                    let (lo, hi) = c.ci.unwrap_or((c.mean, c.mean));
                    Some(Bar {
                        label: a.clone(),
                        value: c.mean / 100.0,
                        lo: lo / 100.0,
                        hi: hi / 100.0,
                    })
                })
                .collect();
            let references = baselines(suite);
            Ok(BarPanel {
                title: title.to_string(),
                x_label: "normalised score".into(),
                bars,
                references,
                x_max: None,
            })
        })
        .collect()
}

/// Normalised curves of `agents`: at each step, the task-stratified bootstrap over seeds.
fn curves(
    s: &Suite,
    agents: &[Agent],
    stem: &Path,
    title: &str,
    resamples: usize,
    seed: u64,
) -> Result<(), String> {
    let series: Vec<Series> = agents
        .iter()
        .filter_map(|a| {
            let per_task: Option<Vec<&Vec<Vec<f64>>>> = s
                .tasks
                .iter()
                .map(|t| s.curves.get(&(t.clone(), a.clone())))
                .collect();
            let per_task = per_task?;
            let mut points = Vec::new();
            let mut band = Vec::new();
            for (k, &step) in s.steps.iter().enumerate() {
                let at: Vec<Vec<f64>> = per_task
                    .iter()
                    .map(|seeds| seeds.iter().map(|c| c[k]).collect())
                    .collect();
                let pairs: Vec<(&str, &[f64])> = s
                    .tasks
                    .iter()
                    .map(String::as_str)
                    .zip(at.iter().map(Vec::as_slice))
                    .collect();
                let i = stratified_bootstrap(&pairs, resamples, seed);
                let x = step as f64;
                points.push((x, i.mean / 100.0));
                band.push((x, i.lo / 100.0, i.hi / 100.0));
            }
            Some(Series {
                label: a.label.clone(),
                points,
                band: Some(band),
            })
        })
        .collect();
    let shade = s.offline_until.map(|end| (0.0, end as f64, "offline"));
    line_plot(
        stem,
        &LinePlot {
            title,
            x_label: "training step",
            y_label: "normalised score",
            log_x: false,
            log_y: false,
            series: &series,
            shade_x: shade,
        },
    )
}
