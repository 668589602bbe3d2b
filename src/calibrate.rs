//! `successrl calibrate RUN`: is the run's critic calibrated on its own rollouts? Every
//! rule's critic is read as a success probability and compared with the Monte Carlo
//! success target of each visited `(s, a)` ([`successrl_deep::calibration`]); writes the
//! rows, a summary with bootstrap intervals and the reliability diagram.

use crate::error::{CliError, CliResult};
use crate::plot::line::{LinePlot, Series, line_plot};
use crate::report::stats::{Interval, stratified_bootstrap};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_deep::calibration::{
    self, Bin, Calibration, EpisodeRecord, Loaded, Options, RolloutPolicy, Row, Summary,
};
use successrl_deep::run::files;

#[derive(Args)]
pub struct CalibrateArgs {
    /// A run directory of `successrl train` (its latest checkpoint is used; the run may
    /// still be training).
    run: PathBuf,
    /// Episodes per task.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Record every K-th step of an episode (every step's reward still enters the targets).
    #[arg(long, default_value_t = 1, value_name = "K")]
    every: usize,
    /// The policy that acts: the stochastic actor (whose value the critic learns) or the
    /// deterministic evaluation actor.
    #[arg(long, default_value = "stochastic", value_parser = ["stochastic", "deterministic"])]
    policy: String,
    /// Seeds the resets, the policy's noise and the bootstrap.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder (default RUN/calibration).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Bins of the reliability diagram over [0, 1].
    #[arg(long, default_value_t = 10, value_name = "K")]
    bins: usize,
    /// Keep only the steps whose Monte Carlo target takes at most this weight (γ^(T−t))
    /// from the critic's own tail at a time limit; 1 keeps every step.
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    max_tail_weight: f64,
    /// Compute backend (flex is the CPU).
    #[arg(long, default_value = "flex")]
    backend: String,
}

/// Bootstrap draws behind each bias interval.
const RESAMPLES: usize = 2000;
/// Per-task curves join the overall one in the diagram up to this many tasks.
const MAX_TASK_CURVES: usize = 6;
/// Tasks listed on the screen at most.
const MAX_TASK_LINES: usize = 12;

pub fn run(args: &CalibrateArgs) -> CliResult {
    let options = Options {
        episodes: args.episodes,
        every: args.every,
        policy: match args.policy.as_str() {
            "deterministic" => RolloutPolicy::Deterministic,
            _ => RolloutPolicy::Stochastic,
        },
        seed: args.seed,
        bins: args.bins,
        max_tail_weight: args.max_tail_weight,
    };
    options.check().map_err(CliError)?;
    let device = successrl_deep::backend::device(&args.backend)
        .map_err(|e| CliError::new(format!("--backend: {e}")))?;
    if !args.run.is_dir() {
        return Err(CliError::new(format!(
            "{}: not a run directory",
            args.run.display()
        )));
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run.join(OWN_FOLDER));
    check_out(&args.run, &out)
        .map_err(|e| CliError::new(format!("--out {}: {e}", out.display())))?;
    let loaded = successrl_deep::run::trained::load(&args.run, &device).map_err(CliError)?;
    check_memory(&loaded, &options).map_err(CliError)?;
    std::fs::create_dir_all(&out).map_err(|e| CliError::new(format!("{}: {e}", out.display())))?;
    let total = options.episodes.saturating_mul(loaded.tasks.len());
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes [{elapsed} < {eta}]")
            .expect("valid template"),
    );
    let c = calibration::calibrate(&loaded, &options, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .map_err(CliError)?;
    bar.finish_and_clear();
    let overall = Reported::of(&c, None, args.seed);
    let tasks: Vec<Reported> = (0..c.tasks.len() as u32)
        .map(|k| Reported::of(&c, Some(k), args.seed))
        .collect();
    write_rows(&out.join("calibration.csv"), &c).map_err(CliError)?;
    let file = SummaryFile {
        run: args.run.display().to_string(),
        env: &c.env,
        rule: &c.rule,
        step: c.step,
        gamma: c.gamma,
        reward_range: [c.range.lo, c.range.hi],
        policy: c.policy,
        episodes_per_task: options.episodes,
        every: c.every,
        seed: c.seed,
        resamples: RESAMPLES,
        overall: &overall,
        tasks: &tasks,
    };
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(&file).expect("the summary serialises");
    std::fs::write(&json, text + "\n")
        .map_err(|e| CliError::new(format!("{}: {e}", json.display())))?;
    plot(&out.join("reliability"), &c, &overall, &tasks).map_err(CliError)?;
    print!("{}", screen(&c, &overall, &tasks, &options, &out));
    Ok(ExitCode::SUCCESS)
}

/// The default `--out` under the run: made for this command's own output (no file of a
/// training run lives there), so it is the one place inside a run that may be written.
const OWN_FOLDER: &str = "calibration";

/// Refuses an output folder that is a run directory, lies inside one or is a file of one:
/// `calibration.csv` would replace the run's own (training-time) table and break its
/// resume. The calibrated run's own [`OWN_FOLDER`] is the exception.
fn check_out(run: &Path, out: &Path) -> Result<(), String> {
    let out = resolve(out)?;
    let run = run
        .canonicalize()
        .map_err(|e| format!("{}: {e}", run.display()))?;
    let own = run.join(OWN_FOLDER);
    for dir in out.ancestors().filter(|d| is_run_dir(d)) {
        if dir == run && out.starts_with(&own) {
            continue;
        }
        return Err(format!(
            "lies in the run directory {} and would overwrite its files; choose a folder \
             outside it, or drop --out to write into {}",
            dir.display(),
            own.display()
        ));
    }
    Ok(())
}

/// A training run's folder: its `run.json`, or its `config.toml` beside a checkpoint
/// (what `successrl train --resume` needs).
fn is_run_dir(dir: &Path) -> bool {
    dir.join(files::RUN_JSON).is_file()
        || (dir.join(files::CONFIG).is_file() && dir.join("checkpoint").is_dir())
}

/// `path` made absolute with its existing part's links resolved; the rest (not there yet,
/// so no links) is taken by its names, `..` included, as `create_dir_all` will.
fn resolve(path: &Path) -> Result<PathBuf, String> {
    use std::path::Component;
    let path = std::path::absolute(path).map_err(|e| e.to_string())?;
    let mut base = path.as_path();
    // The names below the longest existing prefix, last first (`..` kept as a name).
    let mut rest = Vec::new();
    let mut real = loop {
        if let Ok(real) = base.canonicalize() {
            break real;
        }
        match (base.parent(), base.components().next_back()) {
            (Some(parent), Some(last)) => {
                rest.push(last);
                base = parent;
            }
            // The root itself: what is left is taken by its names.
            _ => break base.to_path_buf(),
        }
    };
    for c in rest.iter().rev() {
        match c {
            Component::ParentDir => {
                real.pop();
            }
            Component::Normal(name) => real.push(name),
            _ => {}
        }
    }
    Ok(real)
}

/// Bytes the rollouts' rows (held, then copied per task into its summary) and the
/// reliability bins (per task and overall, in summary.json too) take, checked before any
/// episode runs: `--episodes`, `--every` and `--bins` are user sizes.
fn check_memory(loaded: &Loaded, options: &Options) -> Result<(), String> {
    use successrl_tabular::memory::{check, product};
    let tasks = loaded.tasks.len();
    // The longest episode of any task; one whose length cannot be read here fails in its
    // rollout with its own error.
    let steps = loaded
        .tasks
        .iter()
        .filter_map(|t| successrl_deep::env::describe_with(&t.name, &t.options).ok())
        .map(|s| s.max_episode_steps)
        .max()
        .unwrap_or(1);
    let recorded = steps.div_ceil(options.every);
    let per_row = 2 * std::mem::size_of::<Row>();
    let per_episode = std::mem::size_of::<EpisodeRecord>() + EPISODE_OVERHEAD;
    let rows = product(&[tasks, options.episodes, recorded, per_row]);
    let episodes = product(&[tasks, options.episodes, per_episode]);
    check(
        &format!(
            "--episodes {} with --every {} ({steps} steps per episode, {tasks} task(s))",
            options.episodes, options.every
        ),
        rows.zip(episodes).and_then(|(r, e)| r.checked_add(e)),
    )?;
    let per_bin = std::mem::size_of::<Bin>() + BIN_OVERHEAD;
    check(
        &format!("--bins {}", options.bins),
        product(&[tasks + 1, options.bins, per_bin]),
    )
}

/// Beside an episode's record: its bootstrap sums (a hash map entry) and its values.
const EPISODE_OVERHEAD: usize = 64;
/// Beside a bin: its empty cluster map while it is counted, and its text in summary.json
/// and on the screen.
const BIN_OVERHEAD: usize = 24 + 256;

/// One summary with its bias interval, as summary.json holds it.
#[derive(Serialize)]
struct Reported<'a> {
    task: &'a str,
    /// 95% interval of `bias`: a bootstrap over episodes (see [`bias_interval`]); `None`
    /// with one episode per task, which leaves nothing to resample.
    bias_ci: Option<[f64; 2]>,
    #[serde(flatten)]
    summary: &'a Summary,
}

impl<'a> Reported<'a> {
    /// Task `k`'s summary, or the overall one.
    fn of(c: &'a Calibration, k: Option<u32>, seed: u64) -> Self {
        let (task, summary) = match k {
            Some(k) => (c.tasks[k as usize].as_str(), &c.per_task[k as usize]),
            None => (c.env.as_str(), &c.overall),
        };
        Self {
            task,
            bias_ci: bias_interval(c, k, seed),
            summary,
        }
    }
}

/// The percentile bootstrap of Appendix A.1 over episodes (rows within an episode are
/// correlated, so episodes are the units), stratified by task. The bias is pooled over
/// rows, `Σ (prediction − target) / S` with `S = Σ (1 − tail weight)`
/// ([`successrl_deep::calibration::Summary::bias`]), a ratio the task-stratified mean of
/// episode values cannot express directly: each episode's value is its sum of
/// `prediction − target` scaled by `T·E_t/S` (`T` tasks, `E_t` episodes of its task), so
/// the bootstrap's point estimate is exactly the pooled bias and each draw is the
/// resampled episodes' sum over `S`.
fn bias_interval(c: &Calibration, k: Option<u32>, seed: u64) -> Option<[f64; 2]> {
    bias_bootstrap(c, k, seed).map(|i| [i.lo, i.hi])
}

fn bias_bootstrap(c: &Calibration, k: Option<u32>, seed: u64) -> Option<Interval> {
    let tasks: Vec<u32> = match k {
        Some(k) => vec![k],
        None => (0..c.tasks.len() as u32).collect(),
    };
    let episodes = |t: u32| c.episodes.iter().filter(|e| e.task == t).count();
    if tasks.iter().all(|&t| episodes(t) < 2) {
        return None;
    }
    let mut sums: HashMap<(u32, usize), f64> = HashMap::new();
    let mut seen = 0.0;
    for r in c.rows.iter().filter(|r| tasks.contains(&r.task)) {
        *sums.entry((r.task, r.episode)).or_default() += r.prediction - r.mc_target;
        seen += 1.0 - r.tail_weight;
    }
    let values: Vec<Vec<f64>> = tasks
        .iter()
        .map(|&t| {
            let eps: Vec<usize> = c
                .episodes
                .iter()
                .filter(|e| e.task == t)
                .map(|e| e.episode)
                .collect();
            let scale = tasks.len() as f64 * eps.len() as f64 / seen;
            eps.iter()
                .map(|&e| scale * sums.get(&(t, e)).copied().unwrap_or(0.0))
                .collect()
        })
        .collect();
    let strata: Vec<(&str, &[f64])> = tasks
        .iter()
        .zip(&values)
        .map(|(&t, v)| (c.tasks[t as usize].as_str(), v.as_slice()))
        .collect();
    Some(stratified_bootstrap(&strata, RESAMPLES, seed))
}

#[derive(Serialize)]
struct SummaryFile<'a> {
    run: String,
    env: &'a str,
    rule: &'a str,
    /// The checkpoint's training step.
    step: usize,
    gamma: f64,
    /// `[−R₋, R₊]` of the critic's success construction.
    reward_range: [f64; 2],
    policy: RolloutPolicy,
    episodes_per_task: usize,
    every: usize,
    seed: u64,
    resamples: usize,
    overall: &'a Reported<'a>,
    tasks: &'a [Reported<'a>],
}

fn write_rows(path: &Path, c: &Calibration) -> Result<(), String> {
    let at = |e: csv::Error| format!("{}: {e}", path.display());
    let mut w = csv::Writer::from_path(path).map_err(at)?;
    w.write_record([
        "task",
        "episode",
        "t",
        "prediction",
        "mc_target",
        "tail_weight",
        "terminated",
    ])
    .map_err(at)?;
    let terminated: HashMap<(u32, usize), bool> = c
        .episodes
        .iter()
        .map(|e| ((e.task, e.episode), e.terminated))
        .collect();
    for r in &c.rows {
        w.write_record([
            c.tasks[r.task as usize].clone(),
            r.episode.to_string(),
            r.t.to_string(),
            r.prediction.to_string(),
            r.mc_target.to_string(),
            r.tail_weight.to_string(),
            u8::from(terminated[&(r.task, r.episode)]).to_string(),
        ])
        .map_err(at)?;
    }
    w.flush().map_err(|e| format!("{}: {e}", path.display()))
}

/// The reliability diagram: mean Monte Carlo target over mean prediction per bin with its
/// interval, against the diagonal of a calibrated critic.
fn plot(
    stem: &Path,
    c: &Calibration,
    overall: &Reported,
    tasks: &[Reported],
) -> Result<(), String> {
    let curve = |label: String, s: &Summary, band: bool| Series {
        label,
        points: s
            .bins
            .iter()
            .filter_map(|b| Some((b.mean_prediction?, b.mean_target?)))
            .collect(),
        band: band.then(|| {
            s.bins
                .iter()
                .filter_map(|b| {
                    let [lo, hi] = b.ci?;
                    Some((b.mean_prediction?, lo, hi))
                })
                .collect()
        }),
    };
    let label = |r: &Reported| format!("{} (ECE {:.3})", r.task, r.summary.ece);
    let mut series = vec![curve(label(overall), overall.summary, true)];
    if (2..=MAX_TASK_CURVES).contains(&tasks.len()) {
        series.extend(tasks.iter().map(|t| curve(label(t), t.summary, false)));
    }
    series.push(Series {
        label: "calibrated (target = prediction)".into(),
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        band: None,
    });
    let title = format!(
        "{} critic, step {}: reliability over {} {} rollouts",
        c.rule,
        c.step,
        overall.summary.episodes,
        policy_name(c.policy)
    );
    line_plot(
        stem,
        &LinePlot {
            title: &title,
            x_label: "critic's success prediction of P(s⁺|s, a)",
            y_label: "Monte Carlo success target",
            log_x: false,
            log_y: false,
            series: &series,
            shade_x: None,
        },
    )
}

fn policy_name(p: RolloutPolicy) -> &'static str {
    match p {
        RolloutPolicy::Stochastic => "stochastic",
        RolloutPolicy::Deterministic => "deterministic",
    }
}

/// The one-screen summary.
fn screen(
    c: &Calibration,
    overall: &Reported,
    tasks: &[Reported],
    options: &Options,
    out: &Path,
) -> String {
    let s = overall.summary;
    let interval = |ci: Option<[f64; 2]>| {
        ci.map_or("[no CI: one episode]".to_string(), |[lo, hi]| {
            format!("[{lo:+.4}, {hi:+.4}]")
        })
    };
    let mut text = format!(
        "{} critic of {} at step {}: {} {} episodes per task (seed {}), a row every {} step(s)\n\
         success units: γ = {}, [−R₋, R₊] = [{:.4}, {:.4}] (Theorem 4.4 for value critics)\n\
         rows {}  bias {:+.4} {}  RMSE {:.4}  ECE {:.4}\n\
         mean prediction {:.4}  mean MC target {:.4}  outside [0, 1] {:.1}%  mean tail weight {:.3}\n",
        c.rule,
        c.env,
        c.step,
        options.episodes,
        policy_name(c.policy),
        c.seed,
        c.every,
        c.gamma,
        c.range.lo,
        c.range.hi,
        s.rows,
        s.bias,
        interval(overall.bias_ci),
        s.rmse,
        s.ece,
        s.mean_prediction,
        s.mean_target,
        100.0 * s.outside_unit,
        s.mean_tail_weight,
    );
    text += &format!(
        "episodes {} ({} terminated, mean return {:.2}); {} rewards clipped into range\n",
        s.episodes, s.terminated_episodes, s.mean_return, s.clipped_rewards
    );
    text += "bin            rows   prediction  MC target  95% CI\n";
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    for b in &s.bins {
        let ci =
            b.ci.map_or("-".to_string(), |[l, h]| format!("[{l:.3}, {h:.3}]"));
        text += &format!(
            "[{:.2}, {:.2}) {:>7}  {:>10}  {:>9}  {ci}\n",
            b.lo,
            b.hi,
            b.count,
            opt(b.mean_prediction),
            opt(b.mean_target),
        );
    }
    if tasks.len() > 1 {
        // Many tasks: those with the largest bias either way (summary.json has all).
        let mut shown: Vec<&Reported> = tasks.iter().collect();
        if shown.len() > MAX_TASK_LINES {
            shown.sort_by(|a, b| b.summary.bias.abs().total_cmp(&a.summary.bias.abs()));
            shown.truncate(MAX_TASK_LINES);
            text += &format!(
                "the {MAX_TASK_LINES} of {} tasks with the largest |bias| (all in summary.json):\n",
                tasks.len()
            );
        }
        text += "task                      rows   bias     [95% CI]            ECE\n";
        for t in shown {
            text += &format!(
                "{:<24} {:>6}  {:+.4}  {:<20}  {:.4}\n",
                t.task,
                t.summary.rows,
                t.summary.bias,
                interval(t.bias_ci),
                t.summary.ece
            );
        }
    }
    text += &format!(
        "wrote {}/calibration.csv, summary.json, reliability.png and .svg\n",
        out.display()
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use successrl_deep::calibration::summarise;
    use successrl_tabular::RewardRange;

    /// Two tasks, episodes of unequal lengths and counts: the bootstrap's point estimate
    /// is the pooled bias, per task and overall, and its interval holds it.
    #[test]
    fn the_bootstrap_is_centred_on_the_pooled_bias() {
        let mut rows = Vec::new();
        let mut episodes = Vec::new();
        for (task, lengths) in [(0u32, &[3usize, 9, 1][..]), (1, &[5, 2])] {
            for (e, &n) in lengths.iter().enumerate() {
                for t in 0..n {
                    let p = 0.1 * t as f64 + 0.05 * e as f64 + 0.2 * task as f64;
                    rows.push(Row {
                        task,
                        episode: e,
                        t,
                        prediction: p,
                        mc_target: 0.3,
                        tail_weight: 0.0,
                    });
                }
                episodes.push(EpisodeRecord {
                    task,
                    episode: e,
                    steps: n,
                    terminated: true,
                    episode_return: 0.0,
                    clipped_rewards: 0,
                });
            }
        }
        let of = |k: u32| -> (Vec<Row>, Vec<EpisodeRecord>) {
            (
                rows.iter().filter(|r| r.task == k).cloned().collect(),
                episodes.iter().filter(|e| e.task == k).cloned().collect(),
            )
        };
        let per_task: Vec<Summary> = (0..2)
            .map(|k| {
                let (r, e) = of(k);
                summarise(&r, &e, 4)
            })
            .collect();
        let c = Calibration {
            env: "x/a,b".into(),
            rule: "td".into(),
            gamma: 0.9,
            range: RewardRange::new(-1.0, 1.0).unwrap(),
            step: 0,
            policy: RolloutPolicy::Stochastic,
            every: 1,
            seed: 0,
            tasks: vec!["x/a".into(), "x/b".into()],
            overall: summarise(&rows, &episodes, 4),
            per_task,
            rows,
            episodes,
        };
        for (k, s) in [
            (None, &c.overall),
            (Some(0), &c.per_task[0]),
            (Some(1), &c.per_task[1]),
        ] {
            let i = bias_bootstrap(&c, k, 3).unwrap();
            assert!(
                (i.mean - s.bias).abs() < 1e-12,
                "{k:?}: {} vs {}",
                i.mean,
                s.bias
            );
            assert!(i.lo < s.bias && s.bias < i.hi, "{k:?}: {i:?}");
        }
    }
}
