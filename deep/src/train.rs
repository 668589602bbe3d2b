//! The training loop, top to bottom (CleanRL style), over a task set — a single task is a
//! set of one: phase → act in every task's simulator if the phase collects → update once
//! the replays hold a batch → evaluate, then calibration and task gradients, when due →
//! checkpoint when due or on a stop request. One gradient step per environment step
//! online (RLPD's ratio); the offline phases sample the offline data without stepping the
//! environments. The parts it calls are the modules of [`crate::run`].
//!
//! Outputs in the run directory ([`crate::run::files`]): `config.toml` (the resolved
//! config), `run.json` (env and seed, for `successrl report`), `metrics.csv` and
//! `metrics.jsonl` (one row per evaluation; also as TensorBoard events in `tb/`, and to
//! W&B with `log.wandb`: [`crate::sinks`]), for a multitask set `tasks.csv` and
//! `task_gradients.csv`, with `train.calibration_episodes` `calibration.csv`,
//! `checkpoint/` (the latest checkpoint, with the actor as `actor.safetensors`:
//! [`crate::export`]) and, when a run stops on an error, `failure.txt` (each is replaced
//! whole, so a kill never leaves one torn); `.lock` keeps a second process off the
//! directory. With [`RunOptions::video`], `videos/step_N.mp4`: the first episode of every
//! n-th evaluation.

use crate::agent::{Agent, Pending, resolve_rule};
use crate::calibration::Rollouts;
use crate::checkpoint::RngState;
use crate::config::Config;
use crate::env;
use crate::run::collect::{self, Collector};
use crate::run::dir::{RunDir, files};
use crate::run::evaluate::Evaluator;
use crate::run::metrics::{append_gradients, append_metrics, append_task_metrics, eval_row};
use crate::run::schedule::{Schedule, Sources, online_rows};
use crate::run::state::{LoopState, Window};
use crate::run::{hooks, offline, video};
use crate::sinks::Sinks;
use crate::task_set::TaskSet;
use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Whether a run directory's stored agent is `cfg`'s (what `--resume` requires).
pub use crate::run::dir::check_same_agent;
pub use crate::run::metrics::{EvalRow, TaskEval};
pub use crate::run::trained::{load_agent, run_env_options};
pub use crate::run::video::Video;
pub use crate::seeds::eval_seed;

/// What to run: one environment.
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

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub steps: usize,
    pub last_eval: Option<EvalRow>,
    /// The stop signal that ended the run early, after a checkpoint at `steps`.
    pub stopped_by: Option<i32>,
}

/// What to run: one agent over a multitask set.
#[derive(Clone, Debug)]
pub struct MultitaskSpec {
    pub config: Config,
    pub set: TaskSet,
    pub seed: u64,
    pub out: PathBuf,
    pub device: Device,
    /// As [`RunSpec::stop_after`].
    pub stop_after: Option<usize>,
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
    let set = TaskSet::single(&spec.env, &spec.env_options)?;
    let what = Launch {
        config: &spec.config,
        set: &set,
        seed: spec.seed,
        out: &spec.out,
        device: &spec.device,
        stop_after: spec.stop_after,
    };
    train(&what, resume, options, progress)
}

/// Runs (or, with `resume`, continues) a multitask run: offline on a multitask dataset
/// (MT80), online in one simulator per task, or both (`rlpd`, `offline-online`).
pub fn run_tasks(
    spec: &MultitaskSpec,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    let what = Launch {
        config: &spec.config,
        set: &spec.set,
        seed: spec.seed,
        out: &spec.out,
        device: &spec.device,
        stop_after: spec.stop_after,
    };
    train(&what, resume, &RunOptions::default(), progress)
}

/// A run to train, single-task or multitask alike.
struct Launch<'a> {
    config: &'a Config,
    set: &'a TaskSet,
    seed: u64,
    out: &'a Path,
    device: &'a Device,
    stop_after: Option<usize>,
}

/// The one loop.
fn train(
    launch: &Launch,
    resume: bool,
    options: &RunOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    let (set, seed, out) = (launch.set, launch.seed, launch.out);
    let env_name = set.env_name();
    let schedule = Schedule::of(launch.config);
    // A multitask run records where it posed its tasks (`agent.task_bounds`); resumed
    // without the key, it keeps what it recorded, or what a run whose config.toml
    // predates the key did.
    let agent = &launch.config.agent;
    let recorded = match (resume, agent.task_bounds) {
        (true, None) => crate::run::dir::read_config(out).ok().map(|(c, _)| c),
        _ => None,
    };
    let bounds = match recorded {
        Some(stored) => TaskSet::stored_bounds(
            stored.agent.task_bounds,
            stored.train.protocol,
            stored.agent.rule,
        ),
        None => TaskSet::bounds(agent.task_bounds, agent.rule),
    };
    let mut config = launch.config.clone();
    if !set.is_single() {
        config.agent.task_bounds = Some(bounds);
    }
    let (cfg, t) = (&config, &config.train);
    // Checked before anything is written: a run that cannot record or batch fails at its
    // start.
    let render = match &options.video {
        Some(_) if !set.is_single() => {
            return Err("--video: multitask runs record no videos; train one task".into());
        }
        Some(v) => Some(video::render(&env_name, v)?),
        None => None,
    };
    let agent_spec = set.posed_spec(&cfg.agent, bounds)?;
    // A rule that cannot be resolved against the set (its supports) fails here too.
    resolve_rule(&cfg.agent, &agent_spec)?;
    check_online_rows(cfg, set, &schedule)?;
    if t.calibration_episodes > 0 {
        for k in 0..set.len() {
            let (flag, cut) = (
                "train.calibration_max_tail_weight =",
                t.calibration_max_tail_weight,
            );
            let steps = set.spec(k).max_episode_steps;
            crate::calibration::check_rows_kept(
                flag,
                cut,
                &set.spec(k).name,
                steps,
                cfg.agent.gamma,
            )?;
        }
    }

    let dir = RunDir::open(out)?;
    // A simulator that fails writes its traceback beside the run's files.
    crate::env::bridge::set_log_dir(Some(out));
    let videos = out.join(video::VIDEOS);
    if render.is_some() {
        video::remove_partial(&videos)?;
    }
    // Where each task's rewards go before the rule sees them, offline and online alike.
    let maps: Vec<_> = (0..set.len())
        .map(|k| set.reward_map(bounds, agent_spec.reward_range, k))
        .collect();
    let mut collector = match schedule.collects() {
        true => Some(Collector::new(set, cfg, &maps, seed)?),
        false => None,
    };
    let mut evaluator = Evaluator::new(set, t, render.as_ref())?;
    let data = match &t.offline_data {
        Some(path) if schedule.reads_data() => {
            Some(offline::load(Path::new(path), set, &maps, t.clip_rewards)?)
        }
        _ => None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut agent = Agent::new(
        &cfg.agent,
        &agent_spec,
        &set.action_dims(),
        launch.device,
        &mut rng,
    )?;
    let replays = match collector.is_some() {
        true => collect::replays(set, cfg),
        false => Vec::new(),
    };
    let mut sources = Sources::new(cfg, set.len(), data, replays);
    let calibration_tasks = hooks::calibration_tasks(set, bounds, agent_spec.reward_range);

    // Fresh start or resume.
    let mut state = if resume {
        let episodes = collector.is_some() && !set.is_single();
        let mut restored = dir.resume(
            &env_name,
            set.env_options(),
            seed,
            cfg,
            sources.replays.len(),
            episodes,
        )?;
        agent
            .restore(
                std::mem::take(&mut restored.tensors),
                restored.state.adam_steps,
            )
            .map_err(|e| restored.named(files::TENSORS, e))?;
        for (k, replay) in restored.replays.iter().enumerate() {
            let (o, a) = (agent_spec.obs_dim, agent_spec.action_dim);
            if (replay.obs_dim, replay.action_dim) != (o, a) {
                let theirs = match set.is_single() {
                    true => format!("env {env_name} has {o} and {a}"),
                    false => format!("the set's agent has {o} and {a}"),
                };
                let what = format!(
                    "{}-d observations and {}-d actions, {theirs}",
                    replay.obs_dim, replay.action_dim
                );
                return Err(restored.named(&files::replay(k), what));
            }
        }
        if let Some(c) = &mut collector {
            c.restore(&restored)?;
        }
        rng = restored
            .state
            .rng
            .restore()
            .map_err(|e| restored.named(files::STATE, e))?;
        sources.replays = restored.replays;
        dir.resumed(cfg, restored.state.step)?;
        restored.state
    } else {
        let mut run = serde_json::json!({ "env": env_name, "seed": seed });
        match set.is_single() {
            true => set.env_options().write_run_json(&mut run),
            false => {
                let names: Vec<&str> = set.tasks.iter().map(|t| t.name.as_str()).collect();
                run["tasks"] = names.into();
            }
        }
        if let Some(data) = &sources.data {
            // The offline rewards clipped at load (the metrics' `clipped_rewards` counts
            // the online ones).
            run["offline_clipped_rewards"] = data.clipped_rewards().into();
        }
        dir.start(cfg, &run)?;
        if let Some(c) = &mut collector {
            c.start()?;
        }
        LoopState::new(&env_name, seed, &rng)
    };

    let name = format!("{env_name}-{}-seed{seed}", cfg.agent.rule);
    let mut sinks = Sinks::open(out, cfg, resume.then_some(state.step), &name)?;
    let started = Instant::now();
    let first_step = state.step;
    let last_step = launch
        .stop_after
        .map_or(t.total_steps, |n| (first_step + n).min(t.total_steps));
    let (mut last_eval, mut stopped_by) = (None, None);
    let mut in_flight = InFlight(None);
    // A resume whose checkpoint came from a stop request during an evaluation runs that
    // evaluation first.
    while state.step < last_step || state.eval_pending {
        if !state.eval_pending {
            let step = state.step;
            let fail = |e: String| dir.stop(&format!("stopped at step {step}: {e}"));
            let phase = schedule.phase(step);

            // 1. Act in every task's environment and store the transitions (with the
            // actor of the last update, whose results are checked first).
            if phase.collects() {
                in_flight.finish(&agent, &mut state.window, &dir)?;
                let c = collector
                    .as_mut()
                    .expect("a collecting schedule has a collector");
                c.step(&agent, &mut sources.replays, &mut rng, &mut state)
                    .map_err(fail)?;
            }

            // 2. Sample a batch (offline, online, or both as the phase says) and update,
            // once the replays hold the batch's online rows. The batch is drawn while the
            // device still runs the last update, whose results are read only then: the
            // same draws in the same order as one step at a time, with the host's sampling
            // off the device's critical path.
            if sources.ready(phase) {
                let batch = sources.batch(phase, &mut rng);
                in_flight.finish(&agent, &mut state.window, &dir)?;
                in_flight.0 = Some((step, agent.launch(&batch, &mut rng)));
            }
            state.step += 1;
            state.eval_pending =
                state.step.is_multiple_of(t.eval_every) || state.step == t.total_steps;
        }
        let at = state.step;
        let stopped = |e: String| dir.stop(&format!("stopped at step {at}: {e}"));

        // 3. Evaluate with the deterministic actor, then what is measured after an
        // evaluation: each task's share of the critic's gradient, the calibration. A stop
        // request ends them mid-episode and leaves the evaluation pending; nothing of it is
        // written until all of it has run.
        let mut eval = None;
        if state.eval_pending {
            in_flight.finish(&agent, &mut state.window, &dir)?;
            let phase = schedule.phase(at - 1);
            if let Some(v) = &options.video
                && v.records(state.evals)
            {
                let path = videos.join(format!("step_{at}.mp4"));
                std::fs::create_dir_all(&videos)
                    .map_err(|e| format!("{}: {e}", videos.display()))
                    .and_then(|()| evaluator.record_next_episode(&path))
                    .map_err(stopped)?;
            }
            let per_task = evaluator
                .run(&agent, set, seed, state.evals)
                .map_err(|e| dir.stop(&format!("stopped evaluating at step {at}: {e}")))?;
            let norms = (per_task.is_some() && !set.is_single()).then(|| {
                hooks::task_gradients(&mut agent, &sources, phase, set.len(), seed, state.evals)
            });
            let what = Rollouts {
                env: &env_name,
                step: at,
                obs_width: agent_spec.obs_dim,
                tasks: &calibration_tasks,
            };
            let ended = match &per_task {
                Some(_) => hooks::calibrate(&agent, &what, t, seed, state.evals, out)?,
                None => false,
            };
            if let (Some(per_task), true) = (per_task, ended) {
                state.evals += 1;
                state.eval_pending = false;
                let wall = started.elapsed().as_secs_f64();
                let last_return = collector.as_ref().and_then(Collector::last_return);
                let row = eval_row(&state, phase.name(), &per_task, last_return, wall);
                state.window = Window::default();
                let tables = match &norms {
                    Some(norms) => append_task_metrics(out, at, &per_task)
                        .and_then(|()| append_gradients(out, at, set, norms)),
                    None => Ok(()),
                };
                tables
                    .and_then(|()| append_metrics(out, &row))
                    .map_err(stopped)?;
                sinks.log(&row);
                eval = Some(row.clone());
                last_eval = Some(row);
            }
        }

        // 4. Checkpoint. A stop request (SIGTERM, SIGUSR1, SIGINT: `stop_request`)
        // checkpoints here and ends the loop; `--resume` continues from this step.
        stopped_by = crate::stop_request::requested();
        if at.is_multiple_of(t.checkpoint_every) || at == last_step || stopped_by.is_some() {
            // Never a checkpoint of an update whose checks have not run.
            in_flight.finish(&agent, &mut state.window, &dir)?;
            // The episodes in progress: a set of one's in state.json (the single-task
            // layout), a larger set's in tasks.json.
            let episodes = match &mut collector {
                Some(c) => {
                    c.snapshot();
                    if set.is_single() {
                        state.set_episode(&c.episodes[0]);
                    }
                    (!set.is_single()).then_some(&c.episodes[..])
                }
                None => None,
            };
            state.rng = RngState::of(&rng);
            state.adam_steps = agent.adam_steps();
            dir.checkpoint(&state, &agent, &sources.replays, episodes)?;
        }
        let last_return = collector.as_ref().and_then(Collector::last_return);
        let steps = (first_step, last_step, t.total_steps);
        tick(progress, &state, steps, started, eval, last_return);
        if stopped_by.is_some() {
            break;
        }
    }
    in_flight.finish(&agent, &mut state.window, &dir)?;
    sinks.finish();
    Ok(Summary {
        steps: state.step,
        last_eval,
        stopped_by,
    })
}

/// The update issued at a step whose results are not read yet ([`Agent::launch`]).
struct InFlight(Option<(usize, Pending)>);

impl InFlight {
    /// Reads the update in flight, if any, into the metrics window; a non-finite value
    /// stops the run, naming the update's step.
    fn finish(&mut self, agent: &Agent, window: &mut Window, dir: &RunDir) -> Result<(), String> {
        if let Some((step, pending)) = self.0.take() {
            let stats = agent
                .finish(pending)
                .map_err(|e| dir.stop(&format!("stopped at step {step}: {e}")))?;
            window.add(&stats[0]);
        }
        Ok(())
    }
}

/// A multitask set's online rows are shared equally by its tasks (each task's replay
/// gives the same number), in every phase that draws them.
fn check_online_rows(cfg: &Config, set: &TaskSet, schedule: &Schedule) -> Result<(), String> {
    let (rows, tasks) = (cfg.agent.batch_size, set.len());
    for phase in schedule.phases() {
        let online = online_rows(rows, phase, schedule.reads_data());
        if !online.is_multiple_of(tasks) {
            return Err(match online == rows {
                true => format!(
                    "agent.batch_size {rows}: an online multitask batch takes the same rows \
                     from each of its {tasks} tasks, so it must be a multiple of {tasks}"
                ),
                false => format!(
                    "agent.batch_size {rows} with train.offline_ratio {}: the batch's {online} \
                     online rows come equally from each of its {tasks} tasks, so they must be \
                     a multiple of {tasks}",
                    cfg.train.offline_ratio
                ),
            });
        }
    }
    Ok(())
}

/// The loop's progress report: after an evaluation, every 100 steps and at its last
/// step, with the rate since this process started (`first_step` at `started`).
fn tick(
    progress: &mut dyn FnMut(&Progress),
    state: &LoopState,
    (first_step, last_step, total): (usize, usize, usize),
    started: Instant,
    eval: Option<EvalRow>,
    last_return: Option<f64>,
) {
    if eval.is_some() || state.step.is_multiple_of(100) || state.step == last_step {
        let done = state.step - first_step;
        progress(&Progress {
            step: state.step,
            total,
            steps_per_second: done as f64 / started.elapsed().as_secs_f64().max(1e-9),
            last_return,
            eval,
        });
    }
}
