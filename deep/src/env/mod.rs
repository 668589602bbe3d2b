//! The environment interface the runner trains on: seeded resets, actions in `[−1, 1]^A`
//! (each environment scales them), the reward range the success construction needs
//! (Definition 4.3), and terminated vs truncated endings (only a termination stops
//! bootstrapping). The simulator bridge of the suites plugs in here; [`pendulum`] is a
//! native implementation for tests and CPU demos.

pub mod pendulum;

use successrl_tabular::reward_range::RewardRange;

/// Static facts about an environment.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    pub name: String,
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Bounds `[−R₋, R₊]` on the per-step reward (Definition 4.3).
    pub reward_range: RewardRange,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: usize,
}

/// One transition's outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f64,
    /// The episode reached a terminal state (absorbing: no bootstrap).
    pub terminated: bool,
    /// The episode was cut by a time limit (bootstrap from `obs`).
    pub truncated: bool,
}

pub trait Environment {
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode from a seeded initial state; returns the observation.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Applies an action in `[−1, 1]^A`.
    fn step(&mut self, action: &[f32]) -> Step;
    /// The full mid-episode state, so a checkpoint can resume an episode exactly; `None`
    /// where the simulator cannot export it (a resumed run then starts a new episode).
    fn snapshot(&self) -> Option<Vec<f64>>;
    /// Restores a [`Environment::snapshot`].
    fn restore(&mut self, state: &[f64]) -> Result<(), String>;
}

/// Builds an environment by name.
pub fn make(name: &str) -> Result<Box<dyn Environment>, String> {
    match name {
        "pendulum" => Ok(Box::new(pendulum::Pendulum::new())),
        other => Err(format!(
            "unknown environment `{other}` (available: pendulum)"
        )),
    }
}
