//! The environment interface the runner trains on: seeded resets, actions in `[−1, 1]^A`
//! (each environment scales them), the reward range the success construction needs
//! (Definition 4.3), and terminated vs truncated endings (only a termination stops
//! bootstrapping). [`bridge`] serves the benchmark suites' Python simulators (tasks in
//! [`suites`]) and a user's own gymnasium environments ([`own`]); [`pendulum`] is a
//! native implementation for tests and CPU demos.

pub mod bridge;
pub mod own;
pub mod pendulum;
pub mod pipe;
pub mod suites;

pub use own::EnvOptions;
use std::path::Path;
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
    /// Whether [`Step::success`] means anything (Meta-World).
    pub reports_success: bool,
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
    /// The task's success signal at this step (where [`EnvSpec::reports_success`]).
    pub success: bool,
}

pub trait Environment {
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode from a seeded initial state; returns the observation.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, String>;
    /// Starts applying an action in `[−1, 1]^A`; [`Environment::receive`] returns the
    /// outcome. Split in two so that simulators in child processes step concurrently
    /// (parallel evaluation).
    fn send(&mut self, action: &[f32]) -> Result<(), String>;
    /// The outcome of the last [`Environment::send`].
    fn receive(&mut self) -> Result<Step, String>;
    /// Applies an action in `[−1, 1]^A`.
    fn step(&mut self, action: &[f32]) -> Result<Step, String> {
        self.send(action)?;
        self.receive()
    }
    /// The full mid-episode state, so a checkpoint can resume an episode exactly; `None`
    /// where the simulator cannot export it (a resumed run then starts a new episode).
    fn snapshot(&self) -> Option<Vec<f64>>;
    /// Restores a [`Environment::snapshot`].
    fn restore(&mut self, state: &[f64]) -> Result<(), String>;
    /// Records the episode that the next [`Environment::reset`] starts to an MP4 at `path`:
    /// the frame after the reset and one after every step (steps + 1 frames), written
    /// whole when the episode ends (terminated or truncated). Recording only reads the
    /// simulator state, so the episode is the same as without it.
    fn record_next_episode(&mut self, _path: &Path) -> Result<(), String> {
        Err(format!(
            "{}: this environment cannot render",
            self.spec().name
        ))
    }
}

/// The static facts of an environment by name, without starting it.
pub fn describe(name: &str) -> Result<EnvSpec, String> {
    describe_with(name, &EnvOptions::default())
}

/// [`describe`] with an own environment's options ([`own`]; the others take none).
pub fn describe_with(name: &str, options: &EnvOptions) -> Result<EnvSpec, String> {
    if let Some(own) = own::Own::parse(name) {
        return own::describe(name, &own?, options);
    }
    no_options(name, options)?;
    match name.split_once('/') {
        Some((suite, task)) => Ok(suites::find(suite, task)?.spec()),
        None => Ok(make(name)?.spec().clone()),
    }
}

/// Builds an environment by name: `pendulum` (native) or `suite/task` of the registry
/// ([`suites`]), served through the [`bridge`].
pub fn make(name: &str) -> Result<Box<dyn Environment>, String> {
    make_with(name, &EnvOptions::default())
}

/// [`make`], also for own environments: `gymnasium:ID` and `python:MODULE:CLASS` with
/// their `options` ([`own`]).
pub fn make_with(name: &str, options: &EnvOptions) -> Result<Box<dyn Environment>, String> {
    make_rendering(name, options, None)
}

/// [`make_with`], with the bridge's child set up to record episodes where `render` is
/// given. Only registry tasks render (which runs may record is decided before a run
/// starts, by `train`'s video check); the native pendulum and own environments ignore
/// `render`, and [`Environment::record_next_episode`] refuses on them.
pub fn make_rendering(
    name: &str,
    options: &EnvOptions,
    render: Option<&bridge::Render>,
) -> Result<Box<dyn Environment>, String> {
    if let Some(own) = own::Own::parse(name) {
        return own::make(name, &own?, options);
    }
    no_options(name, options)?;
    match name.split_once('/') {
        None if let Some(variant) = pendulum::Variant::parse(name) => {
            Ok(Box::new(pendulum::Pendulum::variant(name, variant?)))
        }
        None => Err(format!(
            "unknown environment `{name}` (available: pendulum and its variants such as \
             pendulum-m2-l0.5-r100, suite/task such as \
             d4rl/halfcheetah (`successrl tasks` lists them), gymnasium:ID or \
             python:MODULE:CLASS)"
        )),
        Some((suite, task)) => {
            let task = suites::find(suite, task)?;
            let mut options = bridge::BridgeOptions::from_env()?;
            options.render = render.cloned();
            Ok(Box::new(bridge::Bridge::start(&task, &options)?))
        }
    }
}

/// The native and registry environments state their own facts.
fn no_options(name: &str, options: &EnvOptions) -> Result<(), String> {
    match options.is_empty() {
        true => Ok(()),
        false => Err(format!(
            "{name}: --env-module, --reward-range and --episode-steps are for own \
             environments (gymnasium:ID, python:MODULE:CLASS); {name} states its own"
        )),
    }
}
