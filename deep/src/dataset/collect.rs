//! Collects offline data on the real simulators when the dataset hubs are out of reach:
//! the runner drives a bridged task with a behaviour policy while the simulator child
//! records what it serves with the source's own tools — `minari.DataCollector` for the
//! D4RL tasks (a real Minari dataset), ExORL's episode `.npz` layout with physics states
//! for dm_control tasks. Import the result with [`super::import`] like downloaded data.

use crate::agent::Agent;
use crate::env::Environment;
use crate::env::bridge::{Bridge, BridgeOptions};
use crate::env::suites::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::time::Duration;

/// The behaviour policy.
pub enum Policy {
    /// Uniform actions in `[−1, 1]^A` (ExORL-style exploratory data, D4RL "random").
    Random,
    /// A trained actor's stochastic actions (`successrl train` checkpoints).
    Agent(Box<Agent>),
}

/// Where the child writes.
pub enum Layout {
    /// A Minari dataset `dataset_id` under the datasets root `out`.
    Minari { dataset_id: String },
    /// ExORL's `out/<domain>/<algorithm>/buffer/*.npz`.
    Exorl { algorithm: String },
}

pub struct Request {
    pub task: Task,
    pub policy: Policy,
    pub layout: Layout,
    pub episodes: usize,
    pub seed: u64,
    pub out: PathBuf,
}

/// What was collected.
#[derive(Clone, Debug, PartialEq)]
pub struct Collected {
    pub episodes: usize,
    pub steps: usize,
    pub mean_return: f64,
}

/// Every transition as the runner saw it (the tests compare imports against it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    pub episodes: Vec<Served>,
}

/// One episode as served.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Served {
    /// `[(T + 1) · O]`: the reset observation, then one per step.
    pub observations: Vec<f32>,
    /// `[T · A]` as sent, in `[−1, 1]`.
    pub actions: Vec<f32>,
    pub rewards: Vec<f64>,
    /// Whether the episode ended in a terminal state.
    pub terminated: bool,
}

/// Runs `req.episodes` whole episodes; `progress` gets the number finished.
pub fn run(
    req: &Request,
    trace: Option<&mut Trace>,
    progress: &mut dyn FnMut(usize),
) -> Result<Collected, String> {
    let task = &req.task;
    let mut options = BridgeOptions::from_env()?;
    let out = req.out.display().to_string();
    options.extra_args = match &req.layout {
        Layout::Minari { .. } | Layout::Exorl { .. } if task.action_repeat != 1 => {
            return Err(format!(
                "{}: the collectors record simulator steps, this task repeats each action {} \
                 times",
                task.env_name(),
                task.action_repeat
            ));
        }
        Layout::Minari { dataset_id } if task.source == "gymnasium" => {
            let mut args = vec![
                "--collect-minari".into(),
                dataset_id.clone(),
                "--collect-dir".into(),
                out,
            ];
            if let Some([lo, hi]) = task.ref_scores {
                args.extend([
                    "--ref-min-score".into(),
                    lo.to_string(),
                    "--ref-max-score".into(),
                    hi.to_string(),
                ]);
            }
            args
        }
        Layout::Exorl { algorithm } if task.source == "dmc" => vec![
            "--collect-exorl".into(),
            out,
            "--algorithm".into(),
            algorithm.clone(),
        ],
        Layout::Minari { .. } => {
            return Err(format!(
                "{}: Minari collection needs a gymnasium task (D4RL suite); this is a {} task \
                 (use --format exorl for dm_control)",
                task.env_name(),
                task.source
            ));
        }
        Layout::Exorl { .. } => {
            return Err(format!(
                "{}: ExORL collection needs a dm_control task; this is a {} task",
                task.env_name(),
                task.source
            ));
        }
    };
    let mut env = Bridge::start(task, &options)?;
    let mut rng = ChaCha8Rng::seed_from_u64(req.seed);
    let a = task.action_dim;
    let (mut steps, mut total_return) = (0, 0.0);
    let mut seen = Trace::default();
    for e in 0..req.episodes {
        let mut obs = env.reset(crate::seeds::episode_seed(req.seed, e as u64))?;
        let mut ep = Served {
            observations: obs.clone(),
            ..Served::default()
        };
        loop {
            let action = match &req.policy {
                Policy::Random => (0..a).map(|_| rng.random_range(-1.0f32..=1.0)).collect(),
                Policy::Agent(agent) => agent.act(&obs, 0, &mut rng),
            };
            let step = env.step(&action)?;
            ep.observations.extend(&step.obs);
            ep.actions.extend(&action);
            ep.rewards.push(step.reward);
            total_return += step.reward;
            steps += 1;
            obs = step.obs;
            if step.terminated || step.truncated {
                ep.terminated = step.terminated;
                break;
            }
        }
        if trace.is_some() {
            seen.episodes.push(ep);
        }
        progress(e + 1);
    }
    // Minari writes its dataset when the collector closes.
    env.finish(Duration::from_secs(600))?;
    if let Some(t) = trace {
        *t = seen;
    }
    Ok(Collected {
        episodes: req.episodes,
        steps,
        mean_return: total_return / req.episodes.max(1) as f64,
    })
}
