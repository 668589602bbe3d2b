//! Finding the training runs under a directory and reading what the report needs: the
//! task (from `run.json`), the agent (from `config.toml`: rule, bins, ν floor, and any
//! other key in which the runs of one column differ) and the evaluation curve
//! (`metrics.csv`).

use crate::run_groups::{self, Flat};
use crate::sweep::{SPEC_FILE, Spec};
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use successrl_deep::config::Config;

/// One evaluation row.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub step: usize,
    pub offline: bool,
    pub eval_return: f64,
    pub eval_success: f64,
}

#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    /// The environment as the run named it (`pendulum`, `d4rl/halfcheetah`, …).
    pub env: String,
    /// `d4rl`, `exorl`, `mt80`, or the native environment's name (`pendulum`).
    pub suite: String,
    pub task: String,
    pub agent: Agent,
    pub seed: u64,
    /// The task set of a multitask run.
    pub tasks: Option<Vec<String>>,
    /// The run's config flattened ([`run_groups::flatten`]): its identity.
    pub identity: Flat,
    pub total_steps: usize,
    pub curve: Vec<Point>,
    /// A multitask run's per-task TD-MPC2 scores at its last evaluation (`tasks.csv`).
    pub task_scores: Option<Vec<(String, f64)>>,
    /// D4RL's reference returns `[min, max]` of the task: the run's Minari dataset's own
    /// (`ref_min_score`/`ref_max_score` in its metadata), else the task registry's.
    pub ref_scores: Option<[f64; 2]>,
    /// `successrl calibrate`'s overall numbers for the run, where it has
    /// `calibration/summary.json`, else the last row of its calibration over training.
    pub calibration: Option<Calibrated>,
    /// A multitask run's per-task returns at its last evaluation (`tasks.csv`).
    pub task_returns: Option<Vec<(String, f64)>>,
    /// An online multitask run's share of the critic's gradient per task at its last
    /// evaluation (`task_gradients.csv`).
    pub gradient_shares: Option<Vec<(String, f64)>>,
    /// The pooled calibration bias after each evaluation (`calibration.csv`, from
    /// `train.calibration_episodes`); empty without it.
    pub bias_curve: Vec<(usize, f64)>,
    /// A multitask run's calibration bias per task at its last evaluation (the same file).
    pub task_bias: Option<Vec<(String, f64)>>,
}

/// A critic's calibration on its own rollouts, in success probability (Theorem 4.4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibrated {
    /// Mean of prediction − Monte Carlo target.
    pub bias: f64,
    /// Expected calibration error.
    pub ece: f64,
}

/// `DIR/calibration/summary.json`'s overall bias and ECE, if the file is there; else
/// `over_training`, the last pooled row of the calibration over training, if the run has
/// one.
fn calibration(
    dir: &Path,
    over_training: Option<Calibrated>,
) -> Result<Option<Calibrated>, String> {
    let path = dir.join("calibration").join("summary.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(over_training),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let number = |key: &str| {
        json["overall"][key]
            .as_f64()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{}: overall.{key} is not a finite number", path.display()))
    };
    Ok(Some(Calibrated {
        bias: number("bias")?,
        ece: number("ece")?,
    }))
}

/// An agent as the paper's tables name it; ordered as their columns: a sweep's agents in
/// the order of its spec, then agents of runs made outside a sweep in the paper's order of
/// rules.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Agent {
    order: usize,
    bins: usize,
    /// ν floor × 1000 (β-KL only), so agents compare exactly.
    nu_milli: u64,
    /// The values of the config keys that tell this agent from others of its label
    /// ([`split_columns`]); empty where the label alone does.
    variant: String,
    pub label: String,
    rule: String,
}

/// Column positions of agents named by no sweep come after any sweep's.
const OUTSIDE_A_SWEEP: usize = 1 << 20;

impl Agent {
    /// The agent of a run made outside a sweep, from its config (rule, bins, ν floor).
    pub fn of(config: &Config) -> Result<Self, String> {
        let a = &config.agent;
        let (rank, label) = match a.rule.name() {
            "td" => (0, "TD".to_string()),
            "hl-gauss" => (1, format!("HL-Gauss ({} bins)", a.bins)),
            "c51" => (2, format!("Distributional ({} bins)", a.bins)),
            "two-hot" => (3, format!("Two-hot ({} bins)", a.bins)),
            "psplus" => (4, "Ps⁺".to_string()),
            "psplus-log" => (5, "Ps⁺ (log)".to_string()),
            "psplus-beta" => (6, format!("Ps⁺ β-KL (ν={})", a.nu_floor)),
            other => return Err(format!("rule `{other}` has no column in the report")),
        };
        Ok(Self::new(OUTSIDE_A_SWEEP + rank, label, config))
    }

    /// Agent `index` of a sweep spec, under the spec's label.
    pub fn in_sweep(index: usize, label: &str, config: &Config) -> Self {
        Self::new(index, label.to_string(), config)
    }

    fn new(order: usize, label: String, config: &Config) -> Self {
        let a = &config.agent;
        let binned = matches!(a.rule.name(), "hl-gauss" | "c51" | "two-hot");
        Self {
            order,
            bins: if binned { a.bins } else { 0 },
            nu_milli: if a.rule == "psplus-beta" {
                (a.nu_floor * 1000.0).round() as u64
            } else {
                0
            },
            variant: String::new(),
            label,
            rule: a.rule.to_string(),
        }
    }

    /// This agent with the config values `variant` (`learning_rate=0.001`) in its label.
    fn with_variant(&self, variant: String) -> Self {
        Self {
            label: format!("{} ({variant})", self.label),
            variant,
            ..self.clone()
        }
    }

    pub fn is_beta_kl(&self) -> bool {
        self.rule == "psplus-beta"
    }

    pub fn is_psplus(&self) -> bool {
        self.rule == "psplus"
    }
}

#[derive(Deserialize)]
struct RunFile {
    env: String,
    seed: u64,
    /// The task set of a multitask run.
    tasks: Option<Vec<String>>,
}

/// Every run (a directory with `run.json`) under `root`, sorted by suite, task, agent,
/// seed. Runs of a sweep (under a directory holding its `sweep.toml`) take their agent's
/// label and column from the spec, so two agents of one rule (say, two learning rates)
/// stay two columns.
pub fn find(root: &Path) -> Result<Vec<Run>, String> {
    let (mut dirs, mut sweeps) = (Vec::new(), Vec::new());
    walk(root, &mut dirs, &mut sweeps)?;
    let mut named = BTreeMap::new();
    for dir in &sweeps {
        let path = dir.join(SPEC_FILE);
        let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let spec = Spec::parse(&text, &path.display().to_string())?;
        for r in spec.runs(Some(dir))? {
            named.insert(r.out, (r.agent_index, r.agent));
        }
    }
    let runs = dirs
        .iter()
        .map(|d| read(d, named.get(d)))
        .collect::<Result<Vec<_>, _>>()?;
    // A copy of a run, or one reached twice, is one seed, not two: it is counted once
    // and named in a `note:` line ([`run_groups::RunId`], the rule `plot runs` uses).
    let (mut runs, dropped) = run_groups::dedup(
        runs.into_iter()
            .map(|r| {
                let mut identity = r.identity.clone();
                identity.insert("env".into(), r.env.clone());
                if let Some(t) = &r.tasks {
                    identity.insert("tasks".into(), t.join(","));
                }
                let id = run_groups::RunId::new(&r.dir, identity, Some(r.seed));
                (id, r.dir.clone(), r)
            })
            .collect(),
    );
    run_groups::note_duplicates(&dropped);
    if runs.is_empty() {
        return Err(format!(
            "{}: no runs found (directories with run.json, written by `successrl train`)",
            root.display()
        ));
    }
    split_columns(&mut runs);
    runs.sort_by(|a, b| {
        (&a.suite, &a.task, &a.agent, a.seed).cmp(&(&b.suite, &b.task, &b.agent, b.seed))
    });
    Ok(runs)
}

/// A column's runs on one task must share their config (seeds aside): where they do
/// not (say, TD at two learning rates outside a sweep), the agent is split by the keys
/// that differ, each part labelled by its values (`TD (learning_rate=0.001)`), so no two
/// configs ever share a column silently. The keys are gathered per suite over its tasks
/// (runs on different tasks may differ, e.g. in their dataset, and stay one column).
fn split_columns(runs: &mut [Run]) {
    type Cell = (String, String, Agent);
    let mut cells: BTreeMap<Cell, Vec<&Flat>> = BTreeMap::new();
    for r in runs.iter() {
        let cell = (r.suite.clone(), r.task.clone(), r.agent.clone());
        cells.entry(cell).or_default().push(&r.identity);
    }
    let mut keys: BTreeMap<(String, Agent), BTreeSet<String>> = BTreeMap::new();
    for ((suite, _, agent), identities) in cells {
        let differ = run_groups::differing_keys(identities);
        keys.entry((suite, agent)).or_default().extend(differ);
    }
    for r in runs.iter_mut() {
        let Some(k) = keys.get(&(r.suite.clone(), r.agent.clone())) else {
            continue;
        };
        if !k.is_empty() {
            let k: Vec<String> = k.iter().cloned().collect();
            r.agent = r.agent.with_variant(run_groups::describe(&r.identity, &k));
        }
    }
}

/// Each real folder is looked at once ([`run_groups::walk`]): a symlink loop or a
/// second link to a run does not count its runs again.
fn walk(root: &Path, out: &mut Vec<PathBuf>, sweeps: &mut Vec<PathBuf>) -> Result<(), String> {
    run_groups::walk(root, &mut |dir| {
        if dir.join("run.json").is_file() {
            out.push(dir.to_path_buf());
            return false;
        }
        if dir.join(SPEC_FILE).is_file() {
            sweeps.push(dir.to_path_buf());
        }
        true
    })
}

fn read(dir: &Path, in_sweep: Option<&(usize, String)>) -> Result<Run, String> {
    let at = |f: &str| dir.join(f);
    let text = |f: &str| fs::read_to_string(at(f)).map_err(|e| format!("{}: {e}", at(f).display()));
    let run: RunFile = serde_json::from_str(&text("run.json")?)
        .map_err(|e| format!("{}: {e}", at("run.json").display()))?;
    // A multitask run names its suite and set (`mt80/all`); its tasks are checked below.
    match &run.tasks {
        Some(tasks) => {
            let suite = run.env.split_once('/').map_or(run.env.as_str(), |(s, _)| s);
            successrl_deep::task_set::TaskSet::parse(suite, &tasks.join(",")).map(|_| ())
        }
        // An own environment (`gymnasium:ID`) is described with run.json's options.
        None => successrl_deep::train::run_env_options(dir)
            .and_then(|o| successrl_deep::env::describe_with(&run.env, &o))
            .map(|_| ()),
    }
    .map_err(|e| format!("{}: {e}", at("run.json").display()))?;
    let config = Config::parse(
        &text("config.toml")?,
        &at("config.toml").display().to_string(),
    )?;
    let agent = match in_sweep {
        Some((index, label)) => Agent::in_sweep(*index, label, &config),
        None => Agent::of(&config).map_err(|e| format!("{}: {e}", at("config.toml").display()))?,
    };
    let (suite, task) = match run.env.split_once('/') {
        Some((s, t)) => (s.to_string(), t.to_string()),
        // The native pendulum's variants (mass, length, reward scale) are the rows of one
        // table, as a suite's tasks are.
        None if successrl_deep::env::pendulum::Variant::parse(&run.env).is_some() => {
            ("pendulum".to_string(), run.env.clone())
        }
        None => (run.env.clone(), run.env.clone()),
    };
    let dataset = config
        .train
        .offline_data
        .as_ref()
        .and_then(|d| successrl_deep::dataset::read_meta(Path::new(d)).ok())
        .and_then(|m| m.source.ref_min_score.zip(m.source.ref_max_score))
        .map(|(lo, hi)| [lo, hi]);
    let registry = successrl_deep::env::suites::find(&suite, &task)
        .ok()
        .and_then(|t| t.ref_scores);
    let (task_scores, task_returns) = match &run.tasks {
        Some(_) => {
            let rows = last_rows(&step_rows(
                &at(successrl_deep::run::files::TASK_METRICS),
                &[5, 2],
            )?);
            let column = |k: usize| rows.iter().map(|(t, v)| (t.clone(), v[k])).collect();
            (Some(column(0)), Some(column(1)))
        }
        None => (None, None),
    };
    let shares = at(successrl_deep::run::files::GRADIENT_METRICS);
    let gradient_shares = match shares.is_file() {
        true => Some(
            last_rows(&step_rows(&shares, &[3])?)
                .into_iter()
                .map(|(t, v)| (t, v[0]))
                .collect(),
        ),
        false => None,
    };
    let over = at(successrl_deep::run::files::CALIBRATION);
    // step, task, bias, ECE of each evaluation (`all`: pooled).
    let calibrated = match over.is_file() {
        true => step_rows(&over, &[3, 5])?,
        false => Vec::new(),
    };
    let pooled: Vec<_> = calibrated.iter().filter(|r| r.1 == "all").collect();
    let bias_curve = pooled.iter().map(|r| (r.0, r.2[0])).collect();
    let last_pooled = pooled.last().map(|r| Calibrated {
        bias: r.2[0],
        ece: r.2[1],
    });
    let per_task: Vec<_> = calibrated.into_iter().filter(|r| r.1 != "all").collect();
    let task_bias = (!per_task.is_empty()).then(|| {
        last_rows(&per_task)
            .into_iter()
            .map(|(t, v)| (t, v[0]))
            .collect()
    });
    Ok(Run {
        calibration: calibration(dir, last_pooled)?,
        task_scores,
        task_returns,
        gradient_shares,
        bias_curve,
        task_bias,
        ref_scores: dataset.or(registry),
        curve: curve(&at("metrics.csv"))?,
        dir: dir.to_path_buf(),
        env: run.env,
        tasks: run.tasks,
        suite,
        task,
        agent,
        seed: run.seed,
        identity: run_groups::flatten(&config),
        total_steps: config.train.total_steps,
    })
}

/// The rows of a `step,task,…` CSV (`tasks.csv`, `task_gradients.csv`,
/// `calibration.csv`): step, task and the numbers in `columns`.
fn step_rows(path: &Path, columns: &[usize]) -> Result<Vec<(usize, String, Vec<f64>)>, String> {
    let mut reader =
        csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut rows = Vec::new();
    for (i, row) in reader.records().enumerate() {
        let row = row.map_err(|e| format!("{}: {e}", path.display()))?;
        let bad = || {
            format!(
                "{}: line {}: expected step,task and numbers in columns {columns:?}",
                path.display(),
                i + 2
            )
        };
        let step = row.get(0).and_then(|v| v.parse().ok()).ok_or_else(bad)?;
        let task = row.get(1).ok_or_else(bad)?.to_string();
        let values = columns
            .iter()
            .map(|&c| {
                row.get(c)
                    .and_then(|v| v.parse::<f64>().ok())
                    .ok_or_else(bad)
            })
            .collect::<Result<Vec<f64>, String>>()?;
        rows.push((step, task, values));
    }
    Ok(rows)
}

/// The rows of the last step, by task.
fn last_rows(rows: &[(usize, String, Vec<f64>)]) -> Vec<(String, Vec<f64>)> {
    let last = rows.iter().map(|r| r.0).max();
    rows.iter()
        .filter(|r| Some(r.0) == last)
        .map(|(_, t, v)| (t.clone(), v.clone()))
        .collect()
}

fn curve(path: &Path) -> Result<Vec<Point>, String> {
    let mut reader =
        csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let headers = reader
        .headers()
        .map_err(|e| format!("{}: {e}", path.display()))?
        .clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("{}: no column `{name}`", path.display()))
    };
    let (step, phase, ret, success) = (
        column("step")?,
        column("phase")?,
        column("eval_return")?,
        column("eval_success")?,
    );
    let mut points = Vec::new();
    for (i, row) in reader.records().enumerate() {
        let row = row.map_err(|e| format!("{}: {e}", path.display()))?;
        let line = i + 2;
        let num = |k: usize, name: &str| -> Result<f64, String> {
            row.get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| format!("{}: line {line}: `{name}` is not a number", path.display()))
        };
        points.push(Point {
            step: num(step, "step")? as usize,
            offline: row.get(phase) == Some("offline"),
            eval_return: num(ret, "eval_return")?,
            eval_success: num(success, "eval_success")?,
        });
    }
    Ok(points)
}

impl Run {
    /// The final evaluation, which must be at the end of training (the paper scores
    /// every run at exactly its last step).
    pub fn final_point(&self) -> Result<&Point, String> {
        match self.curve.last() {
            Some(p) if p.step == self.total_steps && !p.eval_return.is_finite() => Err(format!(
                "{}: the final evaluation (step {}) has eval_return {}: the run diverged or \
                 the file is damaged; rerun it or move it away",
                self.dir.join("metrics.csv").display(),
                p.step,
                p.eval_return
            )),
            Some(p) if p.step == self.total_steps => Ok(p),
            Some(p) => Err(format!(
                "{}: unfinished run (last evaluation at step {} of {}); finish it with \
                 `successrl train … --resume` or move it away",
                self.dir.display(),
                p.step,
                self.total_steps
            )),
            None => Err(format!("{}: no evaluation yet", self.dir.display())),
        }
    }

    /// The score the paper reports for one evaluation: the return, except on MT80 where
    /// TD-MPC2's normalised score is used (Meta-World success × 100, DMC return ÷ 10).
    pub fn score(&self, p: &Point) -> f64 {
        if self.task_scores.is_some() {
            // A multitask run's metrics already hold the set's TD-MPC2 score.
            return p.eval_return;
        }
        match self.suite.as_str() {
            "mt80" if self.task.starts_with("mw-") => 100.0 * p.eval_success,
            "mt80" => p.eval_return / 10.0,
            _ => p.eval_return,
        }
    }

    /// The lowest return the task's reward bounds allow (for [`super::stats::normalise`]).
    pub fn floor(&self) -> Result<f64, String> {
        let options = successrl_deep::train::run_env_options(&self.dir)?;
        let spec = successrl_deep::env::describe_with(&self.env, &options)?;
        Ok(spec.reward_range.lo.min(0.0) * spec.max_episode_steps as f64)
    }

    /// Whether the suite is scored without per-task normalisation (MT80's score and a
    /// multitask run's mean task score are already on 0–100).
    pub fn prenormalised(&self) -> bool {
        self.suite == "mt80" || self.task_scores.is_some()
    }
}
