//! Where each metrics row goes besides `metrics.csv`/`metrics.jsonl` (`[log]` of the
//! config): TensorBoard event files in `RUN/tb/` ([`tensorboard`], on by default) and
//! Weights & Biases through a Python sidecar ([`wandb`], `log.wandb`). Neither stops a
//! run once it has started: a failed write prints one warning and that sink is dropped.
//!
//! Every numeric column of `metrics.csv` is one scalar, tagged by [`tag`]: `eval_return`
//! → `eval/return`, `critic_loss` → `train/critic_loss`, `wall_seconds` →
//! `time/wall_seconds`; `phase` is `train/online` (1 online, 0 offline). An undefined
//! value (NaN in the CSV: no success signal, no finished episode, no update yet) is not
//! logged.

pub mod tensorboard;
pub mod wandb;

use crate::config::Config;
use crate::env::bridge::BridgeOptions;
use crate::run::metrics::EvalRow;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// The scalar tag of a `metrics.csv` column.
pub fn tag(column: &str) -> String {
    match column {
        "wall_seconds" => "time/wall_seconds".into(),
        "phase" => "train/online".into(),
        c => match c.strip_prefix("eval_") {
            Some(rest) => format!("eval/{rest}"),
            None => format!("train/{c}"),
        },
    }
}

/// The row's scalars by `metrics.csv` column (every column but `step`).
pub fn columns(r: &EvalRow) -> [(&'static str, f64); 14] {
    [
        ("phase", f64::from(u8::from(r.phase == "online"))),
        ("eval_return", r.eval_return),
        ("eval_return_std", r.eval_return_std),
        ("eval_success", r.eval_success),
        ("train_return", r.train_return),
        ("critic_loss", r.critic_loss),
        ("actor_loss", r.actor_loss),
        ("temperature", r.temperature),
        ("entropy", r.entropy),
        ("value", r.value),
        ("critic_grad_norm", r.critic_grad_norm),
        ("floor_fraction", r.floor_fraction),
        ("clipped_rewards", r.clipped_rewards as f64),
        ("wall_seconds", r.wall_seconds),
    ]
}

/// The open sinks of one session of a run.
pub struct Sinks {
    tensorboard: Option<tensorboard::EventWriter>,
    wandb: Option<wandb::Sidecar>,
}

impl Sinks {
    /// No sinks (tests, and runs with every sink off).
    pub fn none() -> Self {
        Self {
            tensorboard: None,
            wandb: None,
        }
    }

    /// The sinks `cfg.log` asks for, for a session of the run in `out` that starts fresh
    /// (`resume_step` `None`) or from the checkpoint at `resume_step`. `name` names the
    /// W&B run unless `WANDB_NAME` does. A TensorBoard file that cannot be created is an
    /// error (nothing has run yet); a W&B sidecar that cannot start is a warning.
    pub fn open(
        out: &Path,
        cfg: &Config,
        resume_step: Option<usize>,
        name: &str,
    ) -> Result<Self, String> {
        let mut sinks = Self::none();
        if cfg.log.tensorboard {
            let dir = out.join("tb");
            let w = tensorboard::EventWriter::create(&dir, resume_step).map_err(|e| {
                format!(
                    "{}: {e} (log.tensorboard = false turns TensorBoard off)",
                    dir.display()
                )
            })?;
            sinks.tensorboard = Some(w);
        }
        if cfg.log.wandb {
            match open_wandb(out, cfg, resume_step, name) {
                Ok(s) => sinks.wandb = Some(s),
                Err(e) => eprintln!("warning: W&B: {e}; the run goes on without W&B"),
            }
        }
        Ok(sinks)
    }

    /// Sends one metrics row to every open sink.
    pub fn log(&mut self, row: &EvalRow) {
        let values: Vec<(String, f64)> = columns(row)
            .into_iter()
            .filter(|(_, v)| !v.is_nan())
            .map(|(c, v)| (tag(c), v))
            .collect();
        if let Some(tb) = &mut self.tensorboard {
            let scalars: Vec<(String, f32)> =
                values.iter().map(|(t, v)| (t.clone(), *v as f32)).collect();
            if let Err(e) = tb.scalars(row.step, &scalars) {
                eprintln!(
                    "warning: {}: {e}; the run goes on without TensorBoard",
                    tb.path.display()
                );
                self.tensorboard = None;
            }
        }
        if let Some(w) = &mut self.wandb {
            let log: serde_json::Map<String, serde_json::Value> =
                values.into_iter().map(|(t, v)| (t, v.into())).collect();
            w.send(serde_json::json!({ "step": row.step, "log": log }));
        }
    }

    /// Lets the W&B sidecar finish its run (waits up to 30 s).
    pub fn finish(&mut self) {
        if let Some(mut w) = self.wandb.take() {
            w.finish(Duration::from_secs(30));
        }
    }
}

/// The W&B run id of a run directory (`RUN/wandb-id`, made on a fresh start), so that a
/// resumed session continues the same W&B run.
fn open_wandb(
    out: &Path,
    cfg: &Config,
    resume_step: Option<usize>,
    name: &str,
) -> Result<wandb::Sidecar, String> {
    let id_path = out.join("wandb-id");
    let id = match (resume_step, std::fs::read_to_string(&id_path)) {
        (Some(_), Ok(id)) if !id.trim().is_empty() => id.trim().to_string(),
        _ => {
            let id = format!("{:016x}", rand::random::<u64>());
            crate::run::dir::replace(&id_path, id.as_bytes())?;
            id
        }
    };
    let options = BridgeOptions::from_env()?;
    let mut command = Command::new(&options.python);
    crate::stop_request::shield(&mut command)
        .args(["-m", "successrl_sim.wandb_sink"])
        .env("PYTHONPATH", &options.package_dir);
    let config = serde_json::to_value(cfg).map_err(|e| e.to_string())?;
    let init = serde_json::json!({
        "id": id,
        "name": name,
        "dir": out,
        "config": config,
        "resume_step": resume_step,
    });
    wandb::Sidecar::spawn(command, &init, &out.join("wandb-sidecar.log"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags_follow_the_csv_columns() {
        assert_eq!(tag("eval_return"), "eval/return");
        assert_eq!(tag("eval_return_std"), "eval/return_std");
        assert_eq!(tag("critic_loss"), "train/critic_loss");
        assert_eq!(tag("wall_seconds"), "time/wall_seconds");
    }

    /// The scalars are the `metrics.csv` columns after `step`, in order.
    #[test]
    fn every_csv_column_but_the_step_is_a_scalar() {
        let row = EvalRow {
            step: 3,
            phase: "offline".into(),
            eval_return: 1.0,
            eval_return_std: 2.0,
            eval_success: f64::NAN,
            train_return: 4.0,
            critic_loss: 5.0,
            actor_loss: 6.0,
            temperature: 7.0,
            entropy: 8.0,
            value: 9.0,
            critic_grad_norm: 10.0,
            floor_fraction: 11.0,
            clipped_rewards: 12,
            wall_seconds: 13.0,
        };
        let names: Vec<&str> = columns(&row).iter().map(|(c, _)| *c).collect();
        let header: Vec<&str> = crate::run::metrics::CSV_HEADER.split(',').skip(1).collect();
        assert_eq!(names, header);
        assert_eq!(columns(&row)[0].1, 0.0, "offline");
        assert_eq!(columns(&row)[12].1, 12.0);
    }
}
