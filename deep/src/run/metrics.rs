//! What an evaluation writes: one row of `metrics.csv` / `metrics.jsonl` (also sent to the
//! TensorBoard and W&B sinks, [`crate::sinks`]), and for a multitask set one row per task
//! in `tasks.csv` and the critic's gradient per task in `task_gradients.csv`. Every table
//! is appended by replacing it whole, so a kill never leaves a torn line.

use super::dir::{self, files};
use super::state::LoopState;
use crate::task_set::TaskSet;
use serde::{Deserialize, Serialize};
use std::path::Path;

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

/// One task's evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskEval {
    pub task: String,
    pub mean_return: f64,
    pub return_std: f64,
    /// Share of successful episodes (NaN where the task has no success signal).
    pub success: f64,
    /// [`crate::task_set::task_score`].
    pub score: f64,
}

/// The metrics row of one evaluation. A set of one: its return, spread and success, and
/// `last_return`, its last finished training episode's. A larger set: `eval_return` is the set's mean task score (on MT80 TD-MPC2's normalised
/// score, the number Table 6 reports), `eval_return_std` its spread over tasks,
/// `eval_success` the mean success rate of the tasks that report one, and no training
/// return (the tasks' returns are not on one scale).
pub(crate) fn eval_row(
    state: &LoopState,
    phase: &str,
    per_task: &[TaskEval],
    last_return: Option<f64>,
    wall_seconds: f64,
) -> EvalRow {
    let (eval_return, eval_return_std, eval_success, train_return) = match per_task {
        [one] => (
            one.mean_return,
            one.return_std,
            one.success,
            last_return.unwrap_or(f64::NAN),
        ),
        _ => {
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
            (score, spread, success, f64::NAN)
        }
    };
    let m = state.window.means();
    EvalRow {
        step: state.step,
        phase: phase.into(),
        eval_return,
        eval_return_std,
        eval_success,
        train_return,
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

pub(crate) const CSV_HEADER: &str = "step,phase,eval_return,eval_return_std,eval_success,train_return,critic_loss,actor_loss,temperature,entropy,value,critic_grad_norm,floor_fraction,clipped_rewards,wall_seconds";

pub(crate) fn append_metrics(out: &Path, row: &EvalRow) -> Result<(), String> {
    let r = row;
    let text = format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}\n",
        r.step,
        r.phase,
        r.eval_return,
        r.eval_return_std,
        r.eval_success,
        r.train_return,
        r.critic_loss,
        r.actor_loss,
        r.temperature,
        r.entropy,
        r.value,
        r.critic_grad_norm,
        r.floor_fraction,
        r.clipped_rewards,
        r.wall_seconds
    );
    dir::append_rows(&out.join(files::METRICS_CSV), Some(CSV_HEADER), &text)?;
    // serde_json writes NaN as null, which readers take as missing.
    let line = serde_json::to_string(row).map_err(|e| e.to_string())?;
    dir::append_rows(&out.join(files::METRICS_JSONL), None, &format!("{line}\n"))
}

const TASK_HEADER: &str = "step,task,eval_return,eval_return_std,eval_success,score";

/// A multitask set's per-task rows of one evaluation (`tasks.csv`).
pub(crate) fn append_task_metrics(
    out: &Path,
    step: usize,
    per_task: &[TaskEval],
) -> Result<(), String> {
    let mut text = String::new();
    for e in per_task {
        text.push_str(&format!(
            "{step},{},{},{},{},{}\n",
            e.task, e.mean_return, e.return_std, e.success, e.score
        ));
    }
    dir::append_rows(&out.join(files::TASK_METRICS), Some(TASK_HEADER), &text)
}

const GRADIENT_HEADER: &str = "step,task,critic_grad_norm,critic_grad_share";

/// Each task's `‖∇ L_critic‖` and its share of the sum (`task_gradients.csv`).
pub(crate) fn append_gradients(
    out: &Path,
    step: usize,
    set: &TaskSet,
    norms: &[f64],
) -> Result<(), String> {
    let total: f64 = norms.iter().sum();
    let mut text = String::new();
    for (task, norm) in set.tasks.iter().zip(norms) {
        text.push_str(&format!("{step},{},{norm},{}\n", task.name, norm / total));
    }
    dir::append_rows(
        &out.join(files::GRADIENT_METRICS),
        Some(GRADIENT_HEADER),
        &text,
    )
}
