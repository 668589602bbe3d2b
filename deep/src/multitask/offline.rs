//! The MT80 protocol's loop (Section 5.1, Appendix A.2–A.3): one agent offline on a
//! multitask dataset (TD-MPC2's MT80, imported), memory-mapped, batches uniform over the
//! set's transitions (as TD-MPC2 samples) or stratified by task.

use super::{MultitaskSpec, TASK_METRICS, TaskSet, append_task_metrics, eval_row, evaluate};
use crate::agent::Agent;
use crate::checkpoint::{RngState, read_tensors};
use crate::dataset::Dataset;
use crate::env::suites;
use crate::env::{EnvOptions, EnvSpec};
use crate::lock::RunLock;
use crate::replay::{self, Replay};
use crate::run_dir::{
    append_metrics, check_finite, resume_from, save_checkpoint, start_fresh, stop, tick,
    truncate_metrics,
};
use crate::sinks::Sinks;
use crate::train::{LoopState, Progress, Summary, Window, offline_rewards};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::Path;
use std::time::Instant;

/// Runs (or, with `resume`, continues) a multitask run.
pub(super) fn run(
    spec: &MultitaskSpec,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary, String> {
    let (cfg, out, set) = (&spec.config, &spec.out, &spec.set);
    let t = &cfg.train;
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
            let row = eval_row(
                &state,
                "offline",
                &per_task,
                started.elapsed().as_secs_f64(),
            );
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
            check_finite(out, state.step, &agent)?;
            state.rng = RngState::of(&rng);
            state.adam_steps = agent.adam_steps();
            save_checkpoint(out, &state, &agent, &replay)?;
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
