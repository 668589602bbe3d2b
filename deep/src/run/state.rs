//! What a checkpoint holds of the loop itself, beside the agent and the replays: the step,
//! the generator, the evaluation count, the update statistics since the last evaluation,
//! and each task's episode in progress.

use crate::agent::UpdateStats;
use crate::checkpoint::RngState;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Loop state saved with every checkpoint (`state.json`). A set of one keeps its episode
/// here (`obs` … `last_return`); a larger set keeps one [`Episode`] per task in
/// `tasks.json` and leaves these empty.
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
    /// The evaluation due at `step` has not ended: a stop request came during it, and a
    /// resume runs it before the next step (absent from a state without one).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub(crate) eval_pending: bool,
}

impl LoopState {
    /// The state of a run before its first step.
    pub(crate) fn new(env: &str, seed: u64, rng: &ChaCha8Rng) -> Self {
        Self {
            env: env.into(),
            seed,
            step: 0,
            episode: 0,
            episode_return: 0.0,
            last_return: None,
            obs: Vec::new(),
            env_state: None,
            rng: RngState::of(rng),
            adam_steps: [0; 3],
            evals: 0,
            window: Window::default(),
            clipped_rewards: 0,
            eval_pending: false,
        }
    }

    /// A set of one's episode, as `state.json` holds it.
    pub(crate) fn episode(&self) -> Episode {
        Episode {
            obs: self.obs.clone(),
            env_state: self.env_state.clone(),
            episode: self.episode,
            episode_return: self.episode_return,
            last_return: self.last_return,
        }
    }

    /// Keeps a set of one's episode in `state.json`.
    pub(crate) fn set_episode(&mut self, e: &Episode) {
        self.obs = e.obs.clone();
        self.env_state = e.env_state.clone();
        self.episode = e.episode;
        self.episode_return = e.episode_return;
        self.last_return = e.last_return;
    }
}

/// One task's episode in progress.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct Episode {
    /// The task's own observation (its native width).
    pub(crate) obs: Vec<f32>,
    pub(crate) env_state: Option<Vec<f64>>,
    pub(crate) episode: u64,
    pub(crate) episode_return: f64,
    pub(crate) last_return: Option<f64>,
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
