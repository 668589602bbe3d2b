//! The training loop, top to bottom (CleanRL style): act, store, sample, update,
//! evaluate, checkpoint. One gradient step per environment step online (RLPD's ratio);
//! the offline protocols sample the offline data without stepping the environment.
//!
//! Outputs in the run directory: `config.toml` (the resolved config), `run.json` (env and
//! seed, for `successrl report`), `metrics.csv` and
//! `metrics.jsonl` (one row per evaluation; also as TensorBoard events in `tb/`, and to
//! W&B with `log.wandb`: [`crate::sinks`]), `checkpoint/` (the latest checkpoint, with
//! the actor as `actor.safetensors`: [`crate::export`]) and,
//! when a run stops on an error, `failure.txt` (module `run_dir`: each is replaced whole,
//! so a kill never leaves one torn); `.lock` keeps a second process off the directory
//! ([`RunLock`]). With [`RunOptions::video`], `videos/step_N.mp4`: the first episode of
//! every n-th evaluation (written through a `.partial` file and renamed when complete).

use crate::agent::{Agent, UpdateStats};
use crate::calibration;
use crate::checkpoint::{self, RngState, read_tensors};
use crate::config::Config;
use crate::dataset::Dataset;
use crate::env::bridge::{self, BridgeOptions, Render};
use crate::env::{self, Environment};
use crate::lock::RunLock;
use crate::replay::{self, Replay, Transition};
/// Whether a run directory's stored agent is `cfg`'s (what `--resume` requires).
pub use crate::run_dir::check_same_agent;
use crate::run_dir::{
    append_metrics, check_finite, read_config, read_state, resume_from, save_checkpoint,
    start_fresh, stop, tick, truncate_metrics,
};
use crate::sinks::Sinks;
use burn::tensor::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fs;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use successrl_tabular::reward_range::RewardRange;

/// What to run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub config: Config,
    pub env: String,
    /// What an own environment needs to be built (none for the others); stored in
    /// `run.json` ([`env::EnvOptions::from_run_json`] reads it back).
    pub env_options: env::EnvOptions,
    pub seed: u64,
    pub out: PathBuf,
    pub device: Device,
    /// Stop after this many gradient steps in this process (for tests of kill-and-resume);
    /// the run's own length is `train.total_steps`.
    pub stop_after: Option<usize>,
}

/// Options of this process that are not part of the run's identity: a resumed run may
/// set them differently.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    pub video: Option<Video>,
}

/// Evaluation videos: the first episode of evaluations 0, n, 2n, … (counted over the
/// whole run, resumes included) as `videos/step_N.mp4`, N the training step.
#[derive(Clone, Debug, PartialEq)]
pub struct Video {
    pub every: NonZeroUsize,
    pub width: u32,
    pub height: u32,
}

impl Video {
    /// Frame size of [`Video::every`] (even sides, as H.264's 4:2:0 needs).
    pub const SIZE: (u32, u32) = (256, 256);

    /// Every `n`-th evaluation at [`Video::SIZE`].
    pub fn every(n: NonZeroUsize) -> Self {
        Self {
            every: n,
            width: Self::SIZE.0,
            height: Self::SIZE.1,
        }
    }

    /// Whether evaluation `index` (0 for the first) is recorded.
    pub fn records(&self, index: usize) -> bool {
        index.is_multiple_of(self.every.get())
    }
}

/// Shown by the caller's progress display.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    pub step: usize,
    pub total: usize,
    pub steps_per_second: f64,
    pub last_return: Option<f64>,
    /// Set on the steps that finished an evaluation.
    pub eval: Option<EvalRow>,
}

/// One row of `metrics.csv` / `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    pub step: usize,
    /// `offline` or `online`.
    pub phase: String,
    pub eval_return: f64,
    pub eval_return_std: f64,
    /// Share of evaluation episodes whose last step reported success (NaN where the
    /// task has no success signal).
    pub eval_success: f64,
    /// Return of the last finished training episode (NaN before the first).
    pub train_return: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub temperature: f64,
    pub entropy: f64,
    pub value: f64,
    pub critic_grad_norm: f64,
    pub floor_fraction: f64,
    /// Training rewards clipped into the task's range so far (`train.clip_rewards`).
    pub clipped_rewards: u64,
    /// Seconds of this process since it started or resumed (not part of the
    /// reproducible record).
    pub wall_seconds: f64,
}

/// Loop state saved with every checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct LoopState {
    pub(crate) env: String,
    pub(crate) seed: u64,
    pub(crate) step: usize,
    pub(crate) episode: u64,
    pub(crate) episode_return: f64,
    pub(crate) last_return: Option<f64>,
    pub(crate) obs: Vec<f32>,
    pub(crate) env_state: Option<Vec<f64>>,
    pub(crate) rng: RngState,
    pub(crate) adam_steps: [u64; 3],
    pub(crate) evals: usize,
    pub(crate) window: Window,
    #[serde(default)]
    pub(crate) clipped_rewards: u64,
}

impl LoopState {
    /// The state of a run before its first step.
    pub(crate) fn new(env: &str, seed: u64, obs: Vec<f32>, rng: &ChaCha8Rng) -> Self {
        Self {
            env: env.into(),
            seed,
            step: 0,
            episode: 0,
            episode_return: 0.0,
            last_return: None,
            obs,
            env_state: None,
            rng: RngState::of(rng),
            adam_steps: [0; 3],
            evals: 0,
            window: Window::default(),
            clipped_rewards: 0,
        }
    }
}

/// Update statistics averaged between evaluations.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct Window {
    count: usize,
    sums: [f64; 7],
}

impl Window {
    pub(crate) fn add(&mut self, s: &UpdateStats) {
        let v = [
            s.critic_loss,
            s.actor_loss,
            s.temperature,
            s.entropy,
            s.value,
            s.critic_grad_norm,
            s.floor_fraction,
        ];
        self.count += 1;
        self.sums.iter_mut().zip(v).for_each(|(a, b)| *a += b);
    }

    pub(crate) fn means(&self) -> [f64; 7] {
        let n = self.count.max(1) as f64;
        self.sums
            .map(|s| if self.count == 0 { f64::NAN } else { s / n })
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub steps: usize,
    pub last_eval: Option<EvalRow>,
    /// The stop signal that ended the run early, after a checkpoint at `steps`.
    pub stopped_by: Option<i32>,
}

/// Runs (or, with `resume`, continues) a training run.
pub fn run(
    spec: &RunSpec,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    run_with(spec, resume, &RunOptions::default(), progress)
}

/// [`run`] with this process's [`RunOptions`].
pub fn run_with(
    spec: &RunSpec,
    resume: bool,
    options: &RunOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    let cfg = &spec.config;
    let out = &spec.out;
    // Checked before anything is written: a run that cannot record fails at its start.
    let render = match &options.video {
        Some(v) => Some(video_render(&spec.env, v)?),
        None => None,
    };
    fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let _lock = RunLock::acquire(out)?;
    let videos = out.join("videos");
    if render.is_some() {
        remove_partial_videos(&videos)?;
    }
    let t = &cfg.train;
    let mut env = env::make_with(&spec.env, &spec.env_options)?;
    // Only the first evaluation environment renders: it runs each evaluation's first
    // episode (`lockstep_episodes` hands slot 0 to it).
    let mut eval_envs = (0..t.eval_envs.min(t.eval_episodes).max(1))
        .map(|k| {
            env::make_rendering(
                &spec.env,
                &spec.env_options,
                render.as_ref().filter(|_| k == 0),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let env_spec = env.spec().clone();
    let offline = match &cfg.train.offline_data {
        Some(path) if cfg.train.protocol != "online" => {
            Some(load_offline(Path::new(path), &env_spec, t.clip_rewards)?)
        }
        _ => None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut agent = Agent::new(
        &cfg.agent,
        &env_spec,
        &[env_spec.action_dim],
        &spec.device,
        &mut rng,
    )?;
    let mut replay = Replay::new(
        env_spec.obs_dim,
        env_spec.action_dim,
        cfg.train.replay_capacity,
    );

    // Fresh start or resume.
    let mut state = if resume {
        let (dir, mut state) = resume_from(out, &spec.env, &spec.env_options, spec.seed, cfg)?;
        let named = |file: &str, e: String| format!("{}: {e}", dir.join(file).display());
        agent
            .restore(read_tensors(&dir.join("tensors.bin"))?, state.adam_steps)
            .map_err(|e| named("tensors.bin", e))?;
        replay = Replay::load(&dir.join("replay.bin"))?;
        if (replay.obs_dim, replay.action_dim) != (env_spec.obs_dim, env_spec.action_dim) {
            return Err(named(
                "replay.bin",
                format!(
                    "{}-d observations and {}-d actions, env {} has {} and {}",
                    replay.obs_dim,
                    replay.action_dim,
                    spec.env,
                    env_spec.obs_dim,
                    env_spec.action_dim
                ),
            ));
        }
        match &state.env_state {
            Some(s) => {
                env.restore(s)
                    .map_err(|e| named("state.json", format!("env_state: {e}")))?;
                if state.obs.len() != env_spec.obs_dim {
                    return Err(named(
                        "state.json",
                        format!(
                            "obs has {} values, env {} observes {}",
                            state.obs.len(),
                            spec.env,
                            env_spec.obs_dim
                        ),
                    ));
                }
            }
            None => state.obs = env.reset(episode_seed(spec.seed, state.episode))?,
        }
        rng = state.rng.restore().map_err(|e| named("state.json", e))?;
        truncate_metrics(out, state.step, &[calibration::OVER_TRAINING])?;
        state
    } else {
        let mut run = serde_json::json!({ "env": spec.env, "seed": spec.seed });
        spec.env_options.write_run_json(&mut run);
        if let Some(data) = &offline {
            // The offline rewards clipped at load (the metrics' `clipped_rewards` counts
            // the online ones).
            run["offline_clipped_rewards"] = data.clipped_rewards().into();
        }
        start_fresh(out, cfg, &run, &[calibration::OVER_TRAINING])?;
        let obs = env.reset(episode_seed(spec.seed, 0))?;
        LoopState::new(&spec.env, spec.seed, obs, &rng)
    };

    let name = format!("{}-{}-seed{}", spec.env, cfg.agent.rule, spec.seed);
    let mut sinks = Sinks::open(out, cfg, resume.then_some(state.step), &name)?;
    let started = Instant::now();
    let first_step = state.step;
    let last_step = spec
        .stop_after
        .map_or(t.total_steps, |n| (first_step + n).min(t.total_steps));
    let (mut last_eval, mut stopped_by) = (None, None);
    while state.step < last_step {
        let step = state.step;
        let online = match t.protocol.as_str() {
            "online" | "rlpd" => true,
            "offline-online" => step >= t.offline_steps,
            _ => false,
        };

        // 1. Act in the environment and store the transition.
        if online {
            let action: Vec<f32> = if replay.len < t.random_steps {
                (0..env_spec.action_dim)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect()
            } else {
                agent.act(&state.obs, 0, &mut rng)
            };
            let s = env
                .step(&action)
                .map_err(|e| stop(out, &format!("stopped at step {step}: {e}")))?;
            state.episode_return += s.reward;
            let reward = match bounded_reward(s.reward, &env_spec, t.clip_rewards) {
                Ok(r) => {
                    state.clipped_rewards += u64::from(r != s.reward);
                    r
                }
                Err(e) => return Err(stop(out, &format!("stopped at step {step}: {e}"))),
            };
            let end = s.terminated || s.truncated;
            replay.push(Transition {
                obs: &state.obs,
                action: &action,
                reward: reward as f32,
                next_obs: &s.obs,
                terminated: s.terminated,
                episode_end: end,
                task: 0,
            });
            state.obs = s.obs;
            if end {
                state.last_return = Some(state.episode_return);
                state.episode_return = 0.0;
                state.episode += 1;
                state.obs = env
                    .reset(episode_seed(spec.seed, state.episode))
                    .map_err(|e| stop(out, &format!("stopped at step {step}: {e}")))?;
            }
        }

        // 2. Sample a batch (RLPD: half offline, half online) and update. Online batches
        // wait for the random warm-up and for a replay that holds at least their online
        // rows: a smaller one would repeat a handful of transitions across the batch (the
        // first online steps of `offline-online`, where `random_steps` is 0).
        let ready = ready(cfg, online, replay.len, offline.is_some());
        if ready {
            let batch = sample(&replay, offline.as_ref(), online, cfg, &mut rng);
            match agent.update(&batch, &mut rng) {
                Ok(stats) => state.window.add(&stats),
                Err(e) => return Err(stop(out, &format!("stopped at step {step}: {e}"))),
            }
        }
        state.step += 1;

        // 3. Evaluate with the deterministic actor; 4. checkpoint.
        let mut eval = None;
        if state.step.is_multiple_of(t.eval_every) || state.step == t.total_steps {
            if let Some(v) = &options.video
                && v.records(state.evals)
            {
                let path = videos.join(format!("step_{}.mp4", state.step));
                fs::create_dir_all(&videos)
                    .map_err(|e| format!("{}: {e}", videos.display()))
                    .and_then(|()| eval_envs[0].record_next_episode(&path))
                    .map_err(|e| stop(out, &format!("stopped at step {}: {e}", state.step)))?;
            }
            let (mean, std, success) = evaluate(
                &agent,
                &mut eval_envs,
                spec.seed,
                state.evals,
                t.eval_episodes,
            )
            .map_err(|e| {
                stop(
                    out,
                    &format!("stopped evaluating at step {}: {e}", state.step),
                )
            })?;
            if t.calibration_episodes > 0 {
                let task = calibration::TaskEnv {
                    name: spec.env.clone(),
                    options: spec.env_options.clone(),
                    action_dim: env_spec.action_dim,
                    own: None,
                };
                let what = calibration::Rollouts {
                    env: &spec.env,
                    step: state.step,
                    obs_width: env_spec.obs_dim,
                    tasks: std::slice::from_ref(&task),
                };
                calibration::after_evaluation(&agent, &what, t, spec.seed, state.evals, out)?;
            }
            state.evals += 1;
            let m = state.window.means();
            let row = EvalRow {
                step: state.step,
                phase: if online { "online" } else { "offline" }.into(),
                eval_return: mean,
                eval_return_std: std,
                eval_success: success,
                train_return: state.last_return.unwrap_or(f64::NAN),
                critic_loss: m[0],
                actor_loss: m[1],
                temperature: m[2],
                entropy: m[3],
                value: m[4],
                critic_grad_norm: m[5],
                floor_fraction: m[6],
                clipped_rewards: state.clipped_rewards,
                wall_seconds: started.elapsed().as_secs_f64(),
            };
            state.window = Window::default();
            append_metrics(out, &row)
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
            check_finite(out, state.step, &agent)?;
            state.env_state = env.snapshot();
            state.rng = RngState::of(&rng);
            state.adam_steps = agent.adam_steps();
            save_checkpoint(out, &state, &agent, &replay)?;
        }
        let steps = (first_step, last_step, t.total_steps);
        tick(progress, &state, steps, started, eval, state.last_return);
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

/// The frames of `video` for `env`: a simulator task, and a GL backend that renders here
/// (a one-line error naming `MUJOCO_GL` otherwise).
fn video_render(env_name: &str, video: &Video) -> Result<Render, String> {
    if env::own::Own::parse(env_name).is_some() {
        return Err(format!(
            "--video: {env_name}: videos are recorded for registry tasks only (e.g. \
             --suite mt80 --task pendulum-swingup)"
        ));
    }
    env::describe(env_name)?;
    let (w, h) = (video.width, video.height);
    if w < 2 || h < 2 || !w.is_multiple_of(2) || !h.is_multiple_of(2) {
        return Err(format!(
            "--video: frames of {w}×{h}: H.264's 4:2:0 needs even sides ≥ 2"
        ));
    }
    if !env_name.contains('/') {
        return Err(format!(
            "--video: the native {env_name} has no renderer; record a simulator task (e.g. \
             --suite mt80 --task pendulum-swingup)"
        ));
    }
    let gl =
        bridge::gl_backend(&BridgeOptions::from_env()?).map_err(|e| format!("--video: {e}"))?;
    Ok(Render {
        width: video.width,
        height: video.height,
        gl,
    })
}

/// Removes the unfinished videos of a process that was killed mid-episode.
fn remove_partial_videos(videos: &Path) -> Result<(), String> {
    let Ok(entries) = fs::read_dir(videos) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "partial") {
            fs::remove_file(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    Ok(())
}

/// The seed of episode `episode` of a run or collection seeded `seed` (distinct per seed).
pub(crate) fn episode_seed(seed: u64, episode: u64) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(episode)
}

/// A training reward inside the task's `[−R₋, R₊]` (Definition 4.3 needs the bound), or
/// clipped into it when `clip` is on; otherwise an error naming the value.
pub(crate) fn bounded_reward(r: f64, spec: &env::EnvSpec, clip: bool) -> Result<f64, String> {
    let range = spec.reward_range;
    if (range.lo..=range.hi).contains(&r) {
        Ok(r)
    } else if clip {
        Ok(r.clamp(range.lo, range.hi))
    } else {
        Err(format!(
            "{}: reward {r} is outside the task's range [{}, {}] (set train.clip_rewards = \
             true to clip and count such rewards)",
            spec.name, range.lo, range.hi
        ))
    }
}

/// Mean and standard deviation of the return of `episodes` deterministic-actor episodes
/// and the share that ended in success, seeded apart from training so evaluation never
/// moves the training generator. The environments step in lockstep (each simulator in
/// its own process works at the same time); episode `e` always has the same seed, so the
/// result does not depend on how many environments share the work.
fn evaluate(
    agent: &Agent,
    envs: &mut [Box<dyn Environment>],
    seed: u64,
    index: usize,
    episodes: usize,
) -> Result<(f64, f64, f64), String> {
    let mut handed = 0;
    let next = |_: usize| {
        let e = handed;
        handed += 1;
        (e < episodes).then(|| (e, eval_seed(seed, index, episodes, e)))
    };
    let mut returns = vec![0.0; episodes];
    let mut successes = vec![false; episodes];
    for (e, ret, success) in
        lockstep_episodes(envs, next, |_, obs| agent.act_deterministic(obs, 0))?
    {
        returns[e] = ret;
        successes[e] = success;
    }
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    let success = if envs[0].spec().reports_success {
        successes.iter().filter(|s| **s).count() as f64 / n
    } else {
        f64::NAN
    };
    Ok((mean, var.sqrt(), success))
}

/// The reset seed of episode `e` of evaluation `index` (`episodes` per evaluation); it
/// never touches the training generator.
pub fn eval_seed(seed: u64, index: usize, episodes: usize, e: usize) -> u64 {
    (seed ^ 0x5eed_e7a1).wrapping_mul(7919) + (index * episodes + e) as u64
}

/// Steps `envs` in lockstep — every running one is sent its action before any is read,
/// so simulators in child processes step at the same time — each running the episodes
/// `next(k)` hands environment `k` (an episode's slot and reset seed) until it hands none,
/// acting with `act(k, obs)`. Returns every episode's slot, return and success.
pub(crate) fn lockstep_episodes(
    envs: &mut [Box<dyn Environment>],
    mut next: impl FnMut(usize) -> Option<(usize, u64)>,
    act: impl Fn(usize, &[f32]) -> Vec<f32>,
) -> Result<Vec<(usize, f64, bool)>, String> {
    let mut done = Vec::new();
    // Per environment: the running episode's slot, return so far and observation.
    let mut running: Vec<Option<(usize, f64, Vec<f32>)>> = Vec::with_capacity(envs.len());
    for (k, env) in envs.iter_mut().enumerate() {
        running.push(match next(k) {
            Some((slot, reset)) => Some((slot, 0.0, env.reset(reset)?)),
            None => None,
        });
    }
    while running.iter().any(Option::is_some) {
        for (k, (env, slot)) in envs.iter_mut().zip(&running).enumerate() {
            if let Some((_, _, obs)) = slot {
                env.send(&act(k, obs))?;
            }
        }
        for (k, (env, slot)) in envs.iter_mut().zip(running.iter_mut()).enumerate() {
            let Some((episode, ret, obs)) = slot else {
                continue;
            };
            let s = env.receive()?;
            *ret += s.reward;
            if s.terminated || s.truncated {
                done.push((*episode, *ret, s.success));
                *slot = match next(k) {
                    Some((e, reset)) => Some((e, 0.0, env.reset(reset)?)),
                    None => None,
                };
            } else {
                *obs = s.obs;
            }
        }
    }
    Ok(done)
}

fn sample(
    replay: &Replay,
    offline: Option<&Dataset>,
    online: bool,
    cfg: &Config,
    rng: &mut ChaCha8Rng,
) -> crate::replay::Batch {
    let (rows, n) = (cfg.agent.batch_size, cfg.agent.n_step);
    match (offline, online) {
        (Some(data), false) => replay::sample(data, rows, n, rng),
        (Some(data), true) if cfg.train.offline_ratio > 0.0 => {
            let from_online = online_rows(cfg, true);
            replay::sample(data, rows - from_online, n, rng).concat(replay.sample(
                from_online,
                n,
                rng,
            ))
        }
        _ => replay.sample(rows, n, rng),
    }
}

/// Whether this step updates: offline batches always; online ones once the replay holds
/// `random_steps` and at least the batch's online rows.
fn ready(cfg: &Config, online: bool, replay_len: usize, has_offline: bool) -> bool {
    let need = cfg
        .train
        .random_steps
        .max(online_rows(cfg, has_offline))
        .max(1);
    !online || replay_len >= need
}

/// The rows of an online batch drawn from the online replay: all of them, or with offline
/// data the share `1 − offline_ratio` (RLPD's half; during `offline-online` fine-tuning
/// `offline_ratio` says whether the offline data keeps being sampled).
fn online_rows(cfg: &Config, has_offline: bool) -> usize {
    let rows = cfg.agent.batch_size;
    if has_offline && cfg.train.offline_ratio > 0.0 {
        rows - (rows as f64 * cfg.train.offline_ratio).round() as usize
    } else {
        rows
    }
}

/// The trained agent of a run directory (its latest checkpoint) and the env it was
/// trained on, e.g. as the behaviour policy of `successrl data collect`.
pub fn load_agent(run_dir: &Path, device: &Device) -> Result<(Agent, String), String> {
    let dir = checkpoint::find(run_dir)?
        .ok_or_else(|| format!("{}: no checkpoint (not a training run?)", run_dir.display()))?;
    let state = read_state(&dir)?;
    let (cfg, _) = read_config(run_dir)?;
    let spec = env::describe_with(&state.env, &run_env_options(run_dir)?)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = Agent::new(&cfg.agent, &spec, &[spec.action_dim], device, &mut rng)?;
    agent.restore(read_tensors(&dir.join("tensors.bin"))?, state.adam_steps)?;
    Ok((agent, state.env))
}

/// The environment options of the run in `run_dir`, from its `run.json`
/// ([`env::EnvOptions::from_run_json`]).
pub fn run_env_options(run_dir: &Path) -> Result<env::EnvOptions, String> {
    let path = run_dir.join("run.json");
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let run: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    env::EnvOptions::from_run_json(&run).map_err(|e| format!("{}: {e}", path.display()))
}

/// The offline data of a run on `spec.name`: the whole dataset, or for multitask data
/// (MT80) the named task's transitions at its native widths, with every reward it
/// samples checked against the task's range ([`offline_rewards`]).
fn load_offline(path: &Path, spec: &env::EnvSpec, clip: bool) -> Result<Dataset, String> {
    let mut data = Dataset::open(path)?;
    if let Some(task) = &data.meta.task
        && data.meta.tasks == 1
        && task != &spec.name
    {
        return Err(format!(
            "{}: the dataset was imported for {task}, this run is on {}",
            path.display(),
            spec.name
        ));
    }
    if data.meta.tasks > 1 {
        let task = match spec.name.split_once('/') {
            Some((suite, name)) => env::suites::find(suite, name)?,
            None => {
                return Err(format!(
                    "{}: multitask data, but {} is not a task of its suite",
                    path.display(),
                    spec.name
                ));
            }
        };
        data = data.select_task(task.index as u32, spec.obs_dim, spec.action_dim)?;
    }
    if data.widths() != (spec.obs_dim, spec.action_dim) {
        let (o, a) = data.widths();
        return Err(format!(
            "{}: transitions are {o}-d observations and {a}-d actions, env {} has {} and {}",
            path.display(),
            spec.name,
            spec.obs_dim,
            spec.action_dim
        ));
    }
    let task = (spec.reward_range, spec.name.clone());
    offline_rewards(&mut data, |_| task.clone(), clip)?;
    Ok(data)
}

/// Offline rewards must lie in their task's `[−R₋, R₊]` like online ones
/// ([`bounded_reward`]): outside it the Ps⁺ target of Eq. (6) leaves `[0, 1]`. A reward
/// outside stops the run naming the episode and step, unless `clip` (`train.clip_rewards`)
/// clips them on read and counts them (`offline_clipped_rewards` in run.json). NaN or
/// infinite rewards (a damaged file) stop it either way. `task_of(index)` gives the
/// range and name of a task index of the data (one task for single-task runs; each
/// episode's own for multitask data).
pub(crate) fn offline_rewards(
    data: &mut Dataset,
    task_of: impl Fn(u32) -> (RewardRange, String),
    clip: bool,
) -> Result<(), String> {
    let range_of = |i: u32| task_of(i).0;
    let check = data.check_rewards(range_of);
    let dir = data.dir.display().to_string();
    if let Some(at) = check.non_finite {
        return Err(format!(
            "{dir}: episode {} step {}: reward {} is not finite (a damaged dataset; import it \
             again)",
            at.episode, at.step, at.reward
        ));
    }
    let Some(at) = check.first_outside else {
        return Ok(());
    };
    let name = task_of(at.task).1;
    if !clip {
        return Err(format!(
            "{dir}: episode {} step {}: reward {} is outside the range [{}, {}] of {name} ({} \
             of its {} rewards are; set train.clip_rewards = true to clip and count them)",
            at.episode, at.step, at.reward, at.range.lo, at.range.hi, check.outside, check.checked
        ));
    }
    let clipped = data.clip_rewards(range_of);
    eprintln!(
        "note: {dir}: {clipped} of {} offline rewards are outside their task's range (first: \
         [{}, {}] of {name}) and are clipped into it (train.clip_rewards; \
         offline_clipped_rewards in run.json)",
        check.checked, at.range.lo, at.range.hi
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> env::EnvSpec {
        env::EnvSpec {
            name: "d4rl/x".into(),
            obs_dim: 1,
            action_dim: 1,
            reward_range: RewardRange::new(-1.0, 2.0).unwrap(),
            max_episode_steps: 10,
            reports_success: false,
        }
    }

    #[test]
    fn rewards_outside_the_range_stop_the_run_unless_clipping_is_asked_for() {
        assert_eq!(bounded_reward(2.0, &spec(), false), Ok(2.0));
        let e = bounded_reward(2.5, &spec(), false).unwrap_err();
        assert!(
            e.contains("d4rl/x: reward 2.5 is outside") && e.contains("[-1, 2]"),
            "{e}"
        );
        assert!(e.contains("clip_rewards"), "{e}");
        assert_eq!(bounded_reward(2.5, &spec(), true), Ok(2.0));
        assert_eq!(bounded_reward(-7.0, &spec(), true), Ok(-1.0));
    }

    /// ExORL's fine-tuning starts with an empty online replay and no random warm-up: no
    /// update may draw a 1024-row batch from fewer transitions; RLPD needs its half.
    #[test]
    fn online_updates_wait_for_a_replay_that_holds_their_rows() {
        let mut exorl = Config::preset("exorl").unwrap();
        exorl.train.offline_data = Some("unused".into());
        assert_eq!(exorl.train.random_steps, 0);
        assert!(ready(&exorl, false, 0, true), "offline phase");
        assert!(!ready(&exorl, true, 1, true));
        assert!(!ready(&exorl, true, 1023, true));
        assert!(ready(&exorl, true, 1024, true));
        exorl.train.offline_ratio = 0.25;
        assert_eq!(online_rows(&exorl, true), 768);
        assert!(ready(&exorl, true, 768, true) && !ready(&exorl, true, 767, true));
        let mut rlpd = Config::preset("d4rl").unwrap();
        rlpd.train.random_steps = 0;
        assert_eq!(online_rows(&rlpd, true), 128);
        assert_eq!(
            online_rows(&rlpd, false),
            256,
            "no offline data: all rows online"
        );
        assert!(!ready(&rlpd, true, 127, true) && ready(&rlpd, true, 128, true));
    }

    /// RLPD's batches: `offline_ratio` of the rows from the dataset (observations +1
    /// here), the rest from the online buffer (−1); offline rows first.
    #[test]
    fn rlpd_batches_mix_offline_and_online_rows_in_the_configured_ratio() {
        use crate::dataset::writer::{Episode, Writer};
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("data");
        let mut w = Writer::create(&dir, 1, 1, 1).unwrap();
        w.episode(&Episode {
            observations: &[1.0; 6],
            actions: &[0.0; 5],
            rewards: &[0.0; 5],
            terminated: &[false; 5],
            truncated: &[false; 5],
            task: 0,
        })
        .unwrap();
        w.finish(None, Default::default()).unwrap();
        let data = Dataset::open(&dir).unwrap();
        let mut replay = Replay::new(1, 1, 10);
        for _ in 0..5 {
            replay.push(Transition {
                obs: &[-1.0],
                action: &[0.0],
                reward: 0.0,
                next_obs: &[-1.0],
                terminated: false,
                episode_end: false,
                task: 0,
            });
        }
        let mut cfg = Config::preset("pendulum").unwrap();
        cfg.agent.batch_size = 10;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (ratio, online, offline_rows) in [
            (0.5, true, 5),
            (0.3, true, 3),
            (0.0, true, 0),
            (0.5, false, 10),
        ] {
            cfg.train.offline_ratio = ratio;
            let b = sample(&replay, Some(&data), online, &cfg, &mut rng);
            let want: Vec<f32> = (0..10)
                .map(|i| if i < offline_rows { 1.0 } else { -1.0 })
                .collect();
            assert_eq!(b.obs, want, "ratio {ratio}, online phase {online}");
        }
    }
}
