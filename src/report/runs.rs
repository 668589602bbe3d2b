//! Finding the training runs under a directory and reading what the report needs: the
//! task (from `run.json`), the agent (from `config.toml`: rule, bins, ν floor) and the
//! evaluation curve (`metrics.csv`).

use serde::Deserialize;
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
    pub total_steps: usize,
    pub curve: Vec<Point>,
}

/// An agent as the paper's tables name it; ordered as their columns.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Agent {
    rank: u8,
    bins: usize,
    /// ν floor × 1000 (β-KL only), so agents compare exactly.
    nu_milli: u64,
    pub label: String,
}

impl Agent {
    pub fn of(config: &Config) -> Result<Self, String> {
        let a = &config.agent;
        let (rank, label) = match a.rule.as_str() {
            "td" => (0, "TD".to_string()),
            "hl-gauss" => (1, format!("HL-Gauss ({} bins)", a.bins)),
            "c51" => (2, format!("Distributional ({} bins)", a.bins)),
            "psplus" => (3, "Ps⁺".to_string()),
            "psplus-log" => (4, "Ps⁺ (log)".to_string()),
            "psplus-beta" => (5, format!("Ps⁺ β-KL (ν={})", a.nu_floor)),
            other => return Err(format!("rule `{other}` has no column in the report")),
        };
        let binned = matches!(rank, 1 | 2);
        Ok(Self {
            rank,
            bins: if binned { a.bins } else { 0 },
            nu_milli: if rank == 5 {
                (a.nu_floor * 1000.0).round() as u64
            } else {
                0
            },
            label,
        })
    }

    pub fn is_beta_kl(&self) -> bool {
        self.rank == 5
    }

    pub fn is_psplus(&self) -> bool {
        self.rank == 3
    }
}

#[derive(Deserialize)]
struct RunFile {
    env: String,
    seed: u64,
}

/// Every run (a directory with `run.json`) under `root`, sorted by suite, task, agent,
/// seed.
pub fn find(root: &Path) -> Result<Vec<Run>, String> {
    let mut dirs = Vec::new();
    walk(root, &mut dirs)?;
    let mut runs = dirs
        .iter()
        .map(|d| read(d))
        .collect::<Result<Vec<_>, _>>()?;
    if runs.is_empty() {
        return Err(format!(
            "{}: no runs found (directories with run.json, written by `successrl train`)",
            root.display()
        ));
    }
    runs.sort_by(|a, b| {
        (&a.suite, &a.task, &a.agent, a.seed).cmp(&(&b.suite, &b.task, &b.agent, b.seed))
    });
    Ok(runs)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), String> {
    if dir.join("run.json").is_file() {
        out.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut subdirs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    for d in subdirs {
        walk(&d, out)?;
    }
    Ok(())
}

fn read(dir: &Path) -> Result<Run, String> {
    let at = |f: &str| dir.join(f);
    let text = |f: &str| fs::read_to_string(at(f)).map_err(|e| format!("{}: {e}", at(f).display()));
    let run: RunFile = serde_json::from_str(&text("run.json")?)
        .map_err(|e| format!("{}: {e}", at("run.json").display()))?;
    let config = Config::parse(
        &text("config.toml")?,
        &at("config.toml").display().to_string(),
    )?;
    let agent = Agent::of(&config).map_err(|e| format!("{}: {e}", at("config.toml").display()))?;
    let (suite, task) = match run.env.split_once('/') {
        Some((s, t)) => (s.to_string(), t.to_string()),
        None => (run.env.clone(), run.env.clone()),
    };
    Ok(Run {
        curve: curve(&at("metrics.csv"))?,
        dir: dir.to_path_buf(),
        env: run.env,
        suite,
        task,
        agent,
        seed: run.seed,
        total_steps: config.train.total_steps,
    })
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
        match self.suite.as_str() {
            "mt80" if self.task.starts_with("mw-") => 100.0 * p.eval_success,
            "mt80" => p.eval_return / 10.0,
            _ => p.eval_return,
        }
    }

    /// The lowest return the task's reward bounds allow (for [`super::stats::normalise`]).
    pub fn floor(&self) -> Result<f64, String> {
        let spec = successrl_deep::env::describe(&self.env)?;
        Ok(spec.reward_range.lo.min(0.0) * spec.max_episode_steps as f64)
    }

    /// Whether the suite is scored without per-task normalisation (MT80's score is
    /// already on 0–100).
    pub fn prenormalised(&self) -> bool {
        self.suite == "mt80"
    }
}
