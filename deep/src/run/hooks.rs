//! What a run measures after each evaluation besides the returns: the critic's calibration
//! over training (`train.calibration_episodes`, [`crate::calibration`]) and, for a
//! multitask set, each task's share of the critic's gradient (`task_gradients.csv`).

use super::dir::{self, files};
use super::schedule::Sources;
use crate::agent::Agent;
use crate::calibration::{self, Calibration, Own, Rollouts, TaskEnv};
use crate::config::{TaskBounds, TrainConfig};
use crate::task_set::TaskSet;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use successrl_tabular::reward_range::RewardRange;

/// The tasks of `set` to roll out. A set of one is read in the critic's own
/// construction; a larger set's every task in its own bounds, whatever `bounds` the
/// agent was trained under, so that both arms of a bounds comparison are measured alike:
/// where [`TaskSet::reward_map`] mapped a task's rewards the critic learned it there;
/// otherwise its prediction (in the set's construction) is carried there through `V` by
/// Theorem 4.4, so every rule reads in the task's units.
pub fn calibration_tasks(set: &TaskSet, bounds: TaskBounds, shared: RewardRange) -> Vec<TaskEnv> {
    (0..set.len())
        .map(|k| {
            let (name, options) = set.env_of(k);
            TaskEnv {
                name,
                options: options.clone(),
                action_dim: set.spec(k).action_dim,
                own: (!set.is_single()).then(|| Own {
                    range: set.tasks[k].reward,
                    learned: set.reward_map(bounds, shared, k).is_some(),
                }),
            }
        })
        .collect()
}

/// With `train.calibration_episodes` > 0, calibrates the live agent
/// ([`calibration::over_training_options`]) and appends the rows to the run's
/// `calibration.csv`. `Ok(false)`: a stop request came before it ended, and nothing was
/// written; an error stops the run.
pub(crate) fn calibrate(
    agent: &Agent,
    what: &Rollouts,
    t: &TrainConfig,
    seed: u64,
    eval: usize,
    out: &Path,
) -> Result<bool, String> {
    if t.calibration_episodes == 0 {
        return Ok(true);
    }
    let options = calibration::over_training_options(t, seed, eval);
    let stop = || crate::stop_request::requested().is_some();
    calibration::calibrate_until(agent, what, &options, &mut |_, _| {}, &stop)
        .and_then(|c| c.map(|c| append_calibration(out, &c)).transpose())
        .map(|written| written.is_some())
        .map_err(|e| {
            let msg = format!("stopped calibrating at step {}: {e}", what.step);
            dir::stop(out, &msg)
        })
}

const CALIBRATION_HEADER: &str = "step,task,rows,bias,rmse,ece,mean_prediction,mean_target";

/// Appends `c`'s rows to the run's `calibration.csv`: one per task and one pooled (`all`;
/// only that one for a single task).
pub fn append_calibration(out: &Path, c: &Calibration) -> Result<(), String> {
    let mut text = String::new();
    let all = std::iter::once(("all", &c.overall));
    let tasks = c.tasks.iter().map(String::as_str).zip(&c.per_task);
    let parts: Vec<_> = match c.tasks.len() {
        1 => all.collect(),
        _ => all.chain(tasks).collect(),
    };
    for (task, s) in parts {
        text.push_str(&format!(
            "{},{task},{},{},{},{},{},{}\n",
            c.step, s.rows, s.bias, s.rmse, s.ece, s.mean_prediction, s.mean_target
        ));
    }
    dir::append_rows(
        &out.join(files::CALIBRATION),
        Some(CALIBRATION_HEADER),
        &text,
    )
}

/// `‖∇ L_critic‖` on a batch of each task's own rows as the phase samples them (NaN
/// before the buffers hold a batch), without an update: the share of the critic's
/// gradient each task gets. From a generator of its own, so probing leaves training's
/// draws as they were.
pub(crate) fn task_gradients(
    agent: &mut Agent,
    sources: &Sources,
    phase: super::schedule::Phase,
    tasks: usize,
    seed: u64,
    eval: usize,
) -> Vec<f64> {
    if !sources.ready(phase) {
        return vec![f64::NAN; tasks];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(crate::seeds::probe_seed(seed, eval));
    (0..tasks)
        .map(|k| {
            let batch = sources.task_batch(phase, k, &mut rng);
            agent.critic_gradient_norm(&batch, &mut rng)
        })
        .collect()
}
