//! One agent over a task set. Offline, the MT80 protocol (Section 5.1, Appendix A.2–A.3,
//! Table 3: TD-MPC2's MT80 dataset, `offline`); online, native tasks that differ in
//! dynamics and reward scale, each in its own simulator (`online`: the mechanism of
//! Section 1 and 5.4 at a size that runs on a CPU). Inputs are padded to the set's
//! widest observation and action with per-task action masks, a learnable task embedding
//! (ℓ2 ≤ 1) goes on the actor's and critic's inputs, one temperature per task with
//! target entropy −0.5 × that task's action dimension. Every evaluation runs every task
//! of the set and scores it ([`task_score`]).

mod offline;
mod online;

pub use online::GRADIENT_METRICS;

use crate::agent::Agent;
use crate::config::Config;
use crate::dataset::Dataset;
use crate::env::suites::{self, Task};
use crate::env::{self, EnvSpec, Environment};
use crate::heads::Rule;
use crate::run_dir::append_rows;
use crate::train::{EvalRow, LoopState, Progress, Summary, eval_seed, lockstep_episodes};
use burn::tensor::Device;
use std::path::{Path, PathBuf};
use successrl_tabular::reward_range::RewardRange;

/// The tasks of one suite that one agent trains on: `all`, TD-MPC2's `mt30` (MT80's 30
/// DeepMind-Control tasks), or names `a,b,…`, in the suite's order (the agent's task
/// index is the position in the set).
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSet {
    pub suite: String,
    /// How the set was named (`all`, `mt30`, `a,b`): the run's environment is
    /// `suite/label`.
    pub label: String,
    pub tasks: Vec<Task>,
}

impl TaskSet {
    pub fn parse(suite: &str, names: &str) -> Result<Self, String> {
        if suite == suites::NATIVE {
            return Self::native(names);
        }
        let all = suites::suite(suite)?;
        let tasks: Vec<Task> = match names {
            "all" => all,
            "mt30" if suite == "mt80" => all.into_iter().filter(|t| t.source == "dmc").collect(),
            list => {
                let wanted: Vec<&str> = list.split(',').map(str::trim).collect();
                if wanted.iter().any(|w| w.is_empty()) {
                    return Err(format!("--tasks `{list}`: an empty task name"));
                }
                for w in &wanted {
                    suites::find(suite, w)?;
                    if wanted.iter().filter(|x| *x == w).count() > 1 {
                        return Err(format!("--tasks `{list}`: `{w}` is named twice"));
                    }
                }
                all.into_iter()
                    .filter(|t| wanted.contains(&t.name.as_str()))
                    .collect()
            }
        };
        if tasks.len() < 2 {
            return Err(format!(
                "--tasks `{names}`: a multitask run needs at least two tasks (one task: --task)"
            ));
        }
        Ok(Self {
            suite: suite.into(),
            label: names.into(),
            tasks,
        })
    }

    /// Native environments `a,b,…` (pendulum variants; at least two), trained online:
    /// each keeps its own reward bounds ([`TaskSet::reward_map`]).
    fn native(names: &str) -> Result<Self, String> {
        let list: Vec<&str> = names.split(',').map(str::trim).collect();
        if list.len() < 2 {
            return Err(format!(
                "--tasks `{names}`: a multitask run needs at least two tasks (one: --env)"
            ));
        }
        let mut tasks = Vec::new();
        for (index, name) in list.iter().enumerate() {
            if name.is_empty() {
                return Err(format!("--tasks `{names}`: an empty task name"));
            }
            if list[..index].contains(name) {
                return Err(format!("--tasks `{names}`: `{name}` is named twice"));
            }
            tasks.push(Task::native(name, index).map_err(|e| format!("--tasks: {e}"))?);
        }
        Ok(Self {
            suite: suites::NATIVE.into(),
            label: names.into(),
            tasks,
        })
    }

    /// Where task `k`'s rewards go before they are stored, for a rule: the Ps⁺ rules pose
    /// every task in its own bounds (Definition 4.3 is per task), so their rewards are
    /// carried from the task's range into the set's by [`RewardRange::map_into`], which
    /// keeps each `(R₋ + r)/(R₋ + R₊)` and so each success target of Eq. 6 exactly. TD
    /// regresses raw returns, and the binned rules (HL-Gauss, Distributional, two-hot)
    /// have one support for the set (one head), the union of the ranges: they see raw
    /// rewards. `None`: stored as they are.
    pub fn reward_map(&self, rule: &Rule, k: usize) -> Option<(RewardRange, RewardRange)> {
        let own = self.tasks[k].reward;
        let shared = self.agent_spec().reward_range;
        let per_task = matches!(rule, Rule::PsPlus | Rule::PsPlusLog | Rule::BetaKl { .. });
        (per_task && own != shared).then_some((own, shared))
    }

    /// `suite/label`, the run's environment name.
    pub fn env_name(&self) -> String {
        format!("{}/{}", self.suite, self.label)
    }

    /// What the agent sees: the set's widest observation and action, the union of the
    /// tasks' reward ranges (one range for every task: the rules' supports and the
    /// success construction of Definition 4.3 are shared), the longest episode.
    pub fn agent_spec(&self) -> EnvSpec {
        let max = |f: fn(&Task) -> usize| self.tasks.iter().map(f).max().unwrap_or(0);
        let lo = self
            .tasks
            .iter()
            .map(|t| t.reward.lo)
            .fold(f64::INFINITY, f64::min);
        let hi = self
            .tasks
            .iter()
            .map(|t| t.reward.hi)
            .fold(f64::NEG_INFINITY, f64::max);
        EnvSpec {
            name: self.env_name(),
            obs_dim: max(|t| t.obs_dim),
            action_dim: max(|t| t.action_dim),
            reward_range: RewardRange::new(lo, hi).expect("the tasks' ranges are valid"),
            max_episode_steps: max(|t| t.episode_steps),
            reports_success: self.tasks.iter().any(|t| t.source == "metaworld"),
        }
    }

    /// The view of multitask `data` that the set trains on ([`Dataset::select_tasks`]):
    /// its tasks' episodes, each under its position in the set.
    pub fn select(&self, data: Dataset) -> Result<Dataset, String> {
        let indices: Vec<u32> = self.tasks.iter().map(|t| t.index as u32).collect();
        let names: Vec<String> = self.tasks.iter().map(Task::env_name).collect();
        data.select_tasks(&indices, &names)
    }

    pub fn action_dims(&self) -> Vec<usize> {
        self.tasks.iter().map(|t| t.action_dim).collect()
    }
}

/// One task's score on 0–100. MT80 as TD-MPC2 scores it (`tdmpc2/evaluate.py`):
/// Meta-World success rate × 100, DeepMind-Control return ÷ 10. A native task: its mean
/// per-step termination-success probability `(R₋ + r)/(R₋ + R₊)` × 100 (Definition 4.3),
/// which is free of the task's reward scale, so tasks of different scales average.
pub fn task_score(task: &Task, mean_return: f64, success_rate: f64) -> f64 {
    match task.source.as_str() {
        "metaworld" => 100.0 * success_rate,
        suites::NATIVE => {
            let per_step = mean_return / task.episode_steps as f64;
            100.0 * task.reward.termination_success(per_step)
        }
        _ => mean_return / 10.0,
    }
}

/// One task's evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskEval {
    pub task: String,
    pub mean_return: f64,
    pub return_std: f64,
    /// Share of successful episodes (Meta-World; NaN elsewhere).
    pub success: f64,
    pub score: f64,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct MultitaskSpec {
    pub config: Config,
    pub set: TaskSet,
    pub seed: u64,
    pub out: PathBuf,
    pub device: Device,
    /// As [`crate::train::RunSpec::stop_after`].
    pub stop_after: Option<usize>,
}

/// Runs (or, with `resume`, continues) a multitask run: offline on a multitask dataset
/// (`train.protocol = "offline"`, MT80) or online in one simulator per task
/// (`"online"`).
pub fn run(
    spec: &MultitaskSpec,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    match spec.config.train.protocol.as_str() {
        "offline" => offline::run(spec, resume, progress),
        "online" => online::run(spec, resume, progress),
        other => Err(format!(
            "train.protocol `{other}`: a multitask run trains offline on its dataset \
             (\"offline\") or online in its tasks' simulators (\"online\")"
        )),
    }
}

/// The metrics row of one evaluation: `eval_return` is the set's mean [`task_score`] (on
/// MT80 TD-MPC2's normalised score, the number Table 6 reports), `eval_return_std` its
/// spread over tasks,
/// `eval_success` the mean success rate of the set's Meta-World tasks.
fn eval_row(state: &LoopState, phase: &str, per_task: &[TaskEval], wall_seconds: f64) -> EvalRow {
    let n = per_task.len() as f64;
    let score = per_task.iter().map(|e| e.score).sum::<f64>() / n;
    let spread = (per_task
        .iter()
        .map(|e| (e.score - score).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let rates: Vec<f64> = per_task
        .iter()
        .map(|e| e.success)
        .filter(|s| !s.is_nan())
        .collect();
    let success = match rates.len() {
        0 => f64::NAN,
        k => rates.iter().sum::<f64>() / k as f64,
    };
    let m = state.window.means();
    EvalRow {
        step: state.step,
        phase: phase.into(),
        eval_return: score,
        eval_return_std: spread,
        eval_success: success,
        train_return: f64::NAN,
        critic_loss: m[0],
        actor_loss: m[1],
        temperature: m[2],
        entropy: m[3],
        value: m[4],
        critic_grad_norm: m[5],
        floor_fraction: m[6],
        clipped_rewards: state.clipped_rewards,
        wall_seconds,
    }
}

/// Every task of the set, `eval_episodes` episodes each, `eval_envs` simulators (of
/// different tasks) stepped at once; observations are zero-padded to the agent's width
/// and only a task's own action dimensions reach its simulator.
fn evaluate(
    agent: &Agent,
    set: &TaskSet,
    seed: u64,
    index: usize,
    t: &crate::config::TrainConfig,
) -> Result<Vec<TaskEval>, String> {
    let width = set.agent_spec().obs_dim;
    let episodes = t.eval_episodes.max(1);
    let mut results = Vec::with_capacity(set.tasks.len());
    for chunk in set.tasks.chunks(t.eval_envs.max(1)) {
        let base = results.len();
        let mut envs: Vec<Box<dyn Environment>> = chunk
            .iter()
            .map(|task| env::make(&task.env_name()))
            .collect::<Result<_, _>>()?;
        // Simulator `k` runs its own task's episodes; slot `k · episodes + e`.
        let mut handed = vec![0; chunk.len()];
        let next = |k: usize| {
            let e = handed[k];
            handed[k] += 1;
            (e < episodes).then(|| (k * episodes + e, eval_seed(seed, index, episodes, e)))
        };
        let act = |k: usize, obs: &[f32]| {
            let mut padded = obs.to_vec();
            padded.resize(width, 0.0);
            let mut action = agent.act_deterministic(&padded, (base + k) as u32);
            action.truncate(chunk[k].action_dim);
            action
        };
        let mut returns = vec![vec![0.0; episodes]; chunk.len()];
        let mut successes = vec![vec![false; episodes]; chunk.len()];
        for (slot, ret, success) in lockstep_episodes(&mut envs, next, act)? {
            returns[slot / episodes][slot % episodes] = ret;
            successes[slot / episodes][slot % episodes] = success;
        }
        for (k, task) in chunk.iter().enumerate() {
            let n = episodes as f64;
            let mean = returns[k].iter().sum::<f64>() / n;
            let std = (returns[k].iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
            let success = if task.source == "metaworld" {
                successes[k].iter().filter(|s| **s).count() as f64 / n
            } else {
                f64::NAN
            };
            results.push(TaskEval {
                task: task.name.clone(),
                mean_return: mean,
                return_std: std,
                success,
                score: task_score(task, mean, if success.is_nan() { 0.0 } else { success }),
            });
        }
    }
    Ok(results)
}

/// Per-task evaluations, one row per task and evaluation.
pub const TASK_METRICS: &str = "tasks.csv";
const TASK_HEADER: &str = "step,task,eval_return,eval_return_std,eval_success,score";

fn append_task_metrics(out: &Path, step: usize, per_task: &[TaskEval]) -> Result<(), String> {
    let mut text = String::new();
    for e in per_task {
        text.push_str(&format!(
            "{step},{},{},{},{},{}\n",
            e.task, e.mean_return, e.return_std, e.success, e.score
        ));
    }
    append_rows(&out.join(TASK_METRICS), Some(TASK_HEADER), &text)
}
