//! One agent over a task set: the MT80 protocol (Section 5.1, Appendix A.2–A.3, Table 3).
//! Offline on a multitask dataset (TD-MPC2's MT80, imported), memory-mapped; inputs padded
//! to the set's widest observation and action with per-task action masks, a learnable
//! task embedding (ℓ2 ≤ 1) on the actor's and critic's inputs, one temperature per task
//! with target entropy −0.5 × that task's action dimension. Every evaluation runs every
//! task of the set and scores it as TD-MPC2 does (Meta-World success × 100, DMC return
//! ÷ 10, mean over tasks).
//!
//! The loop reads top to bottom: sample a batch (uniform over the set's transitions, as
//! TD-MPC2 samples, or stratified by task), update, evaluate, checkpoint.

use crate::agent::Agent;
use crate::checkpoint::{RngState, read_tensors};
use crate::config::Config;
use crate::dataset::Dataset;
use crate::env::suites::{self, Task};
use crate::env::{self, EnvOptions, EnvSpec, Environment};
use crate::lock::RunLock;
use crate::replay::{self, Replay};
use crate::run_dir::{
    append_metrics, append_rows, resume_from, save_checkpoint, start_fresh, stop, truncate_metrics,
};
use crate::sinks::Sinks;
use crate::train::{
    EvalRow, LoopState, Progress, Summary, Window, eval_seed, lockstep_episodes, offline_rewards,
};
use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;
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

/// TD-MPC2's normalised score of one task (`tdmpc2/evaluate.py`): Meta-World success rate
/// × 100, DeepMind-Control return ÷ 10.
pub fn tdmpc2_score(task: &Task, mean_return: f64, success_rate: f64) -> f64 {
    match task.source.as_str() {
        "metaworld" => 100.0 * success_rate,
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

/// Runs (or, with `resume`, continues) a multitask run.
pub fn run(
    spec: &MultitaskSpec,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    let (cfg, out, set) = (&spec.config, &spec.out, &spec.set);
    let t = &cfg.train;
    if t.protocol != "offline" {
        return Err(format!(
            "train.protocol `{}`: a multitask run trains offline on its dataset (\"offline\")",
            t.protocol
        ));
    }
    let path = t
        .offline_data
        .as_ref()
        .ok_or("a multitask run needs train.offline_data (a TD-MPC2 import)")?;
    fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let _lock = RunLock::acquire(out)?;
    let agent_spec = set.agent_spec();
    let data = load(Path::new(path), set, &agent_spec, t.clip_rewards)?;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut agent = Agent::new(
        &cfg.agent,
        &agent_spec,
        &set.action_dims(),
        &spec.device,
        &mut rng,
    )?;
    // Checkpoints hold a replay buffer; an offline run's is empty.
    let replay = Replay::new(agent_spec.obs_dim, agent_spec.action_dim, 1);
    let name = set.env_name();

    let mut state = if resume {
        let (dir, state) = resume_from(out, &name, &EnvOptions::default(), spec.seed, cfg)?;
        let tensors = dir.join("tensors.bin");
        agent
            .restore(read_tensors(&tensors)?, state.adam_steps)
            .map_err(|e| format!("{}: {e}", tensors.display()))?;
        rng = state
            .rng
            .restore()
            .map_err(|e| format!("{}: {e}", dir.join("state.json").display()))?;
        truncate_metrics(out, state.step, &[TASK_METRICS])?;
        state
    } else {
        let names: Vec<&str> = set.tasks.iter().map(|t| t.name.as_str()).collect();
        let mut run = serde_json::json!({ "env": name, "seed": spec.seed, "tasks": names });
        if t.clip_rewards {
            run["offline_clipped_rewards"] = data.clipped_rewards().into();
        }
        start_fresh(out, cfg, &run, &[TASK_METRICS])?;
        // No environment steps: the state's observation stays empty.
        LoopState::new(&name, spec.seed, Vec::new(), &rng)
    };

    let run_name = format!("{name}-{}-seed{}", cfg.agent.rule, spec.seed);
    let mut sinks = Sinks::open(out, cfg, resume.then_some(state.step), &run_name)?;
    let started = Instant::now();
    let first_step = state.step;
    let last_step = spec
        .stop_after
        .map_or(t.total_steps, |n| (first_step + n).min(t.total_steps));
    let (rows, n) = (cfg.agent.batch_size, cfg.agent.n_step);
    let (mut last_eval, mut stopped_by) = (None, None);
    while state.step < last_step {
        // 1. A batch of the set's transitions, and an update.
        let batch = match t.task_sampling.as_str() {
            "stratified" => data.sample_stratified(rows, n, &mut rng),
            _ => replay::sample(&data, rows, n, &mut rng),
        };
        match agent.update(&batch, &mut rng) {
            Ok(stats) => state.window.add(&stats),
            Err(e) => return Err(stop(out, &format!("stopped at step {}: {e}", state.step))),
        }
        state.step += 1;

        // 2. Evaluate every task with the deterministic actor; 3. checkpoint.
        let mut eval = None;
        if state.step.is_multiple_of(t.eval_every) || state.step == t.total_steps {
            let per_task = evaluate(&agent, set, spec.seed, state.evals, t).map_err(|e| {
                stop(
                    out,
                    &format!("stopped evaluating at step {}: {e}", state.step),
                )
            })?;
            state.evals += 1;
            let row = eval_row(&state, &per_task, started.elapsed().as_secs_f64());
            state.window = Window::default();
            append_task_metrics(out, state.step, &per_task)
                .and_then(|()| append_metrics(out, &row))
                .map_err(|e| stop(out, &format!("stopped at step {}: {e}", state.step)))?;
            sinks.log(&row);
            eval = Some(row.clone());
            last_eval = Some(row);
        }
        // A stop request (SIGTERM, SIGUSR1, SIGINT: `stop_request`) checkpoints here and
        // ends the loop; `--resume` continues from this step.
        stopped_by = crate::stop_request::requested();
        if state.step.is_multiple_of(t.checkpoint_every)
            || state.step == last_step
            || stopped_by.is_some()
        {
            if let Some(path) = agent.first_non_finite_parameter() {
                let msg = format!(
                    "stopped at step {}: non-finite parameter {path}",
                    state.step
                );
                return Err(stop(out, &msg));
            }
            state.rng = RngState::of(&rng);
            state.adam_steps = agent.adam_steps();
            save_checkpoint(out, &state, &agent, &replay)?;
        }
        let done = state.step - first_step;
        if eval.is_some() || state.step.is_multiple_of(100) || state.step == last_step {
            progress(&Progress {
                step: state.step,
                total: t.total_steps,
                steps_per_second: done as f64 / started.elapsed().as_secs_f64().max(1e-9),
                last_return: None,
                eval,
            });
        }
        if stopped_by.is_some() {
            break;
        }
    }
    sinks.finish();
    Ok(Summary {
        steps: state.step,
        last_eval,
        stopped_by,
    })
}

/// The metrics row of one evaluation: `eval_return` is the set's TD-MPC2 normalised
/// score (the number Table 6 reports), `eval_return_std` its spread over tasks,
/// `eval_success` the mean success rate of the set's Meta-World tasks.
fn eval_row(state: &LoopState, per_task: &[TaskEval], wall_seconds: f64) -> EvalRow {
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
        phase: "offline".into(),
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
        clipped_rewards: 0,
        wall_seconds,
    }
}

/// The set's data at the agent's padded widths, its rewards checked against each task's
/// own range (clipped into it with `clip`).
fn load(path: &Path, set: &TaskSet, agent_spec: &EnvSpec, clip: bool) -> Result<Dataset, String> {
    let data = Dataset::open(path)?;
    let (o, a) = data.widths();
    if data.meta.tasks <= 1 {
        return Err(format!(
            "{}: single-task data; a multitask run needs a multitask import \
             (`successrl data import … --format tdmpc2`)",
            path.display()
        ));
    }
    if let Some(t) = set.tasks.iter().find(|t| t.index >= data.meta.tasks) {
        return Err(format!(
            "{}: {} task slots, task {} is index {}",
            path.display(),
            data.meta.tasks,
            t.env_name(),
            t.index
        ));
    }
    if let Some(t) = set.tasks.iter().find(|t| t.obs_dim > o || t.action_dim > a) {
        return Err(format!(
            "{}: observations {o}-d and actions {a}-d, narrower than task {} ({} and {})",
            path.display(),
            t.env_name(),
            t.obs_dim,
            t.action_dim
        ));
    }
    let mut data = set
        .select(data)?
        .narrow(agent_spec.obs_dim, agent_spec.action_dim)?;
    let all = suites::suite(&set.suite)?;
    offline_rewards(
        &mut data,
        |i| (all[i as usize].reward, all[i as usize].env_name()),
        clip,
    )?;
    Ok(data)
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
                score: tdmpc2_score(task, mean, if success.is_nan() { 0.0 } else { success }),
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
