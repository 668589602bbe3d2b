//! One agent learning a task set online, one simulator per task: the multitask mechanism
//! of Section 1 and 5.4 (tasks whose rewards differ in scale share one critic) at a size
//! that runs on a CPU, e.g. pendulum variants of other masses, lengths and reward scales.
//!
//! Each step, every task's simulator takes one action and stores its transition in that
//! task's own buffer; the update's batch takes the same number of rows from every task, so
//! the tasks get equal data and differ only in what their targets ask of the critic. Each
//! task keeps its own reward bounds ([`TaskSet::reward_map`]). After each evaluation the
//! critic's gradient norm is read on one task's rows at a time, without an update: the
//! share of the critic's gradient each task gets (`task_gradients.csv`).
//!
//! The loop reads top to bottom: act in every task, update, evaluate and probe,
//! checkpoint (each task's buffer, episode and simulator state included).

use super::{MultitaskSpec, TASK_METRICS, TaskSet, append_task_metrics, eval_row, evaluate};
use crate::agent::Agent;
use crate::calibration;
use crate::checkpoint::{RngState, read_tensors};
use crate::env::{self, EnvOptions, Environment};
use crate::lock::RunLock;
use crate::replay::{Batch, Replay, Transition};
use crate::run_dir::{
    append_metrics, append_rows, check_finite, resume_from, save_checkpoint_with, start_fresh,
    stop, tick, truncate_metrics,
};
use crate::sinks::Sinks;
use crate::train::{LoopState, Progress, Summary, Window, bounded_reward, episode_seed, eval_seed};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::Path;
use std::time::Instant;

/// The critic's gradient on each task's rows, per evaluation.
pub const GRADIENT_METRICS: &str = "task_gradients.csv";
const GRADIENT_HEADER: &str = "step,task,critic_grad_norm,critic_grad_share";

/// The tasks' episodes in progress, in each checkpoint.
const TASKS_STATE: &str = "tasks.json";

/// One task's episode in progress.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct TaskLoop {
    obs: Vec<f32>,
    env_state: Option<Vec<f64>>,
    episode: u64,
    episode_return: f64,
    last_return: Option<f64>,
}

/// Task `k`'s buffer in a checkpoint (task 0's where a single-task run keeps its own).
fn replay_file(k: usize) -> String {
    match k {
        0 => "replay.bin".into(),
        k => format!("replay.{k}.bin"),
    }
}

/// Task `k`'s episodes are seeded apart from the other tasks'.
fn task_seed(seed: u64, k: usize) -> u64 {
    seed ^ ((k as u64 + 1) << 40)
}

fn padded(v: &[f32], width: usize) -> Vec<f32> {
    let mut v = v.to_vec();
    v.resize(width, 0.0);
    v
}

pub(super) fn run(
    spec: &MultitaskSpec,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    let (cfg, out, set) = (&spec.config, &spec.out, &spec.set);
    let t = &cfg.train;
    if t.offline_data.is_some() {
        return Err(
            "train.offline_data: an online multitask run collects its own data \
                    (train.protocol = \"offline\" trains on a dataset)"
                .into(),
        );
    }
    let tasks = set.tasks.len();
    let (rows, n) = (cfg.agent.batch_size, cfg.agent.n_step);
    if !rows.is_multiple_of(tasks) {
        return Err(format!(
            "agent.batch_size {rows}: an online multitask batch takes the same rows from \
             each of its {tasks} tasks, so it must be a multiple of {tasks}"
        ));
    }
    fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let _lock = RunLock::acquire(out)?;
    let agent_spec = set.agent_spec();
    let (obs_width, action_width) = (agent_spec.obs_dim, agent_spec.action_dim);
    let mut envs: Vec<Box<dyn Environment>> = set
        .tasks
        .iter()
        .map(|task| env::make(&task.env_name()))
        .collect::<Result<_, _>>()?;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut agent = Agent::new(
        &cfg.agent,
        &agent_spec,
        &set.action_dims(),
        &spec.device,
        &mut rng,
    )?;
    let maps: Vec<_> = (0..tasks)
        .map(|k| set.reward_map(&agent.head.rule, k))
        .collect();
    let mut replays: Vec<Replay> = (0..tasks)
        .map(|_| Replay::new(obs_width, action_width, t.replay_capacity))
        .collect();
    let name = set.env_name();
    let task_envs = calibration::task_envs(set, &agent.head.rule, true);
    let extra = [TASK_METRICS, GRADIENT_METRICS, calibration::OVER_TRAINING];

    let (mut state, mut loops) = if resume {
        let (dir, state) = resume_from(out, &name, &EnvOptions::default(), spec.seed, cfg)?;
        let named = |file: &str, e: String| format!("{}: {e}", dir.join(file).display());
        agent
            .restore(read_tensors(&dir.join("tensors.bin"))?, state.adam_steps)
            .map_err(|e| named("tensors.bin", e))?;
        rng = state.rng.restore().map_err(|e| named("state.json", e))?;
        for (k, replay) in replays.iter_mut().enumerate() {
            *replay = Replay::load(&dir.join(replay_file(k)))?;
            if (replay.obs_dim, replay.action_dim) != (obs_width, action_width) {
                return Err(named(
                    &replay_file(k),
                    format!(
                        "{}-d observations and {}-d actions, the set's agent has {obs_width} \
                         and {action_width}",
                        replay.obs_dim, replay.action_dim
                    ),
                ));
            }
        }
        let text = fs::read_to_string(dir.join(TASKS_STATE))
            .map_err(|e| named(TASKS_STATE, e.to_string()))?;
        let loops: Vec<TaskLoop> =
            serde_json::from_str(&text).map_err(|e| named(TASKS_STATE, e.to_string()))?;
        if loops.len() != tasks {
            return Err(named(
                TASKS_STATE,
                format!("{} tasks, the set has {tasks}", loops.len()),
            ));
        }
        for (k, (env, l)) in envs.iter_mut().zip(&loops).enumerate() {
            let task = &set.tasks[k];
            if l.obs.len() != task.obs_dim || l.obs.iter().any(|x| !x.is_finite()) {
                return Err(named(
                    TASKS_STATE,
                    format!("task {}: a damaged observation", task.name),
                ));
            }
            if let Some(s) = &l.env_state {
                env.restore(s)
                    .map_err(|e| named(TASKS_STATE, format!("task {}: {e}", task.name)))?;
            }
        }
        truncate_metrics(out, state.step, &extra)?;
        (state, loops)
    } else {
        let names: Vec<&str> = set.tasks.iter().map(|t| t.name.as_str()).collect();
        let run = serde_json::json!({ "env": name, "seed": spec.seed, "tasks": names });
        start_fresh(out, cfg, &run, &extra)?;
        let loops = envs
            .iter_mut()
            .enumerate()
            .map(|(k, env)| {
                Ok(TaskLoop {
                    obs: env.reset(episode_seed(task_seed(spec.seed, k), 0))?,
                    env_state: None,
                    episode: 0,
                    episode_return: 0.0,
                    last_return: None,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        (LoopState::new(&name, spec.seed, Vec::new(), &rng), loops)
    };

    let run_name = format!("{name}-{}-seed{}", cfg.agent.rule, spec.seed);
    let mut sinks = Sinks::open(out, cfg, resume.then_some(state.step), &run_name)?;
    let started = Instant::now();
    let first_step = state.step;
    let last_step = spec
        .stop_after
        .map_or(t.total_steps, |n| (first_step + n).min(t.total_steps));
    // Updates wait for the random warm-up and for buffers that hold a batch's rows.
    let need = t.random_steps.max(rows / tasks).max(1);
    let (mut last_eval, mut stopped_by) = (None, None);
    while state.step < last_step {
        let step = state.step;
        let fail = |e: String| stop(out, &format!("stopped at step {step}: {e}"));

        // 1. Every task's simulator takes one step; its transition goes to its buffer.
        for (k, task) in set.tasks.iter().enumerate() {
            let l = &mut loops[k];
            let obs = padded(&l.obs, obs_width);
            let action: Vec<f32> = if replays[k].len < t.random_steps {
                let own: Vec<f32> = (0..task.action_dim)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                padded(&own, action_width)
            } else {
                agent.act(&obs, k as u32, &mut rng)
            };
            let s = envs[k]
                .step(&action[..task.action_dim])
                .map_err(|e| fail(format!("task {}: {e}", task.name)))?;
            l.episode_return += s.reward;
            let reward = bounded_reward(s.reward, &task.spec(), t.clip_rewards).map_err(&fail)?;
            state.clipped_rewards += u64::from(reward != s.reward);
            let stored = match &maps[k] {
                // A terminal state enters s⁺ with c = R₋/(R₋ + R₊): the shared range must
                // give it the task's own c for the map to keep Eq. 6's targets.
                Some((own, shared))
                    if s.terminated
                        && (own.terminal_success() - shared.terminal_success()).abs() > 1e-12 =>
                {
                    return Err(fail(format!(
                        "task {} terminated, and its bounds [{}, {}] give a terminal state \
                         another success probability than the set's [{}, {}]",
                        task.name, own.lo, own.hi, shared.lo, shared.hi
                    )));
                }
                Some((own, shared)) => own.map_into(shared, reward),
                None => reward,
            };
            let end = s.terminated || s.truncated;
            replays[k].push(Transition {
                obs: &obs,
                action: &action,
                reward: stored as f32,
                next_obs: &padded(&s.obs, obs_width),
                terminated: s.terminated,
                episode_end: end,
                task: k as u32,
            });
            l.obs = s.obs;
            if end {
                l.last_return = Some(l.episode_return);
                l.episode_return = 0.0;
                l.episode += 1;
                l.obs = envs[k]
                    .reset(episode_seed(task_seed(spec.seed, k), l.episode))
                    .map_err(|e| fail(format!("task {}: {e}", task.name)))?;
            }
        }

        // 2. An update on a batch with the same rows from every task.
        if replays.iter().all(|r| r.len >= need) {
            let batch = replays
                .iter()
                .map(|r| r.sample(rows / tasks, n, &mut rng))
                .reduce(Batch::concat)
                .expect("a set has tasks");
            match agent.update(&batch, &mut rng) {
                Ok(stats) => state.window.add(&stats),
                Err(e) => return Err(fail(e.to_string())),
            }
        }
        state.step += 1;

        // 3. Evaluate every task with the deterministic actor and read each task's share
        // of the critic's gradient; 4. checkpoint.
        let mut eval = None;
        if state.step.is_multiple_of(t.eval_every) || state.step == t.total_steps {
            let per_task = evaluate(&agent, set, spec.seed, state.evals, t).map_err(|e| {
                stop(
                    out,
                    &format!("stopped evaluating at step {}: {e}", state.step),
                )
            })?;
            let norms = probe(&mut agent, &replays, rows, n, need, spec.seed, state.evals);
            let what = calibration::Rollouts {
                env: &name,
                step: state.step,
                obs_width,
                tasks: &task_envs,
            };
            calibration::after_evaluation(&agent, &what, t, spec.seed, state.evals, out)?;
            state.evals += 1;
            let row = eval_row(&state, "online", &per_task, started.elapsed().as_secs_f64());
            state.window = Window::default();
            append_task_metrics(out, state.step, &per_task)
                .and_then(|()| append_gradients(out, state.step, set, &norms))
                .and_then(|()| append_metrics(out, &row))
                .map_err(|e| stop(out, &format!("stopped at step {}: {e}", state.step)))?;
            sinks.log(&row);
            eval = Some(row.clone());
            last_eval = Some(row);
        }
        stopped_by = crate::stop_request::requested();
        if state.step.is_multiple_of(t.checkpoint_every)
            || state.step == last_step
            || stopped_by.is_some()
        {
            check_finite(out, state.step, &agent)?;
            for (l, env) in loops.iter_mut().zip(&envs) {
                l.env_state = env.snapshot();
            }
            state.rng = RngState::of(&rng);
            state.adam_steps = agent.adam_steps();
            let files = checkpoint_files(&loops, &replays)
                .map_err(|e| stop(out, &format!("stopped at step {}: {e}", state.step)))?;
            save_checkpoint_with(out, &state, &agent, &replays[0], &files)?;
        }
        let steps = (first_step, last_step, t.total_steps);
        tick(progress, &state, steps, started, eval, None);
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

/// `‖∇ L_critic‖` on `rows` of each task's own transitions (NaN before the buffers hold a
/// batch), from a generator of its own: probing leaves training's draws as they were.
fn probe(
    agent: &mut Agent,
    replays: &[Replay],
    rows: usize,
    n: usize,
    need: usize,
    seed: u64,
    eval: usize,
) -> Vec<f64> {
    if replays.iter().any(|r| r.len < need) {
        return vec![f64::NAN; replays.len()];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(eval_seed(seed, eval, 1, 0) ^ 0x67_7261_6473);
    replays
        .iter()
        .map(|r| {
            let batch = r.sample(rows, n, &mut rng);
            agent.critic_gradient_norm(&batch, &mut rng)
        })
        .collect()
}

fn append_gradients(out: &Path, step: usize, set: &TaskSet, norms: &[f64]) -> Result<(), String> {
    let total: f64 = norms.iter().sum();
    let mut text = String::new();
    for (task, norm) in set.tasks.iter().zip(norms) {
        text.push_str(&format!("{step},{},{norm},{}\n", task.name, norm / total));
    }
    append_rows(&out.join(GRADIENT_METRICS), Some(GRADIENT_HEADER), &text)
}

/// The checkpoint's files beyond a single-task run's: the tasks' episodes and every
/// buffer after task 0's.
fn checkpoint_files(
    loops: &[TaskLoop],
    replays: &[Replay],
) -> Result<Vec<(String, Vec<u8>)>, String> {
    let json = serde_json::to_vec_pretty(loops).map_err(|e| format!("{TASKS_STATE}: {e}"))?;
    let mut files = vec![(TASKS_STATE.to_string(), json)];
    for (k, replay) in replays.iter().enumerate().skip(1) {
        let mut bytes = Vec::new();
        replay
            .write_to(&mut bytes)
            .map_err(|e| format!("{}: {e}", replay_file(k)))?;
        files.push((replay_file(k), bytes));
    }
    Ok(files)
}
