//! Run configuration: every hyper-parameter of Appendix A.2–A.3 by name, read from TOML.
//! The presets in `configs/deep/` carry Tables 1–3 (D4RL, ExORL, MT80) and a small
//! Pendulum setup for CPU; a config file may set any subset of keys over a preset.

use crate::nets::{MlpShape, Precision};
use serde::{Deserialize, Serialize};

/// The agent: rule, networks, optimiser and the SAC-style update (Appendix A.2–A.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// `td`, `hl-gauss`, `c51`, `two-hot`, `psplus`, `psplus-log` or `psplus-beta`.
    pub rule: RuleName,
    /// Discount γ.
    pub gamma: f64,
    /// `n` of the `n`-step targets (β-KL: 1, Appendix A.4).
    pub n_step: usize,
    pub batch_size: usize,
    /// Critic ensemble size (next-state quantities are combined by
    /// `critic_aggregation`).
    pub critics: usize,
    /// How the members combine into the target's next-state quantity and the actor's
    /// readout: `mean` (Appendix A.2) or `min` (SAC's clipped double Q).
    #[serde(default)]
    pub critic_aggregation: Aggregation,
    /// `true`: SAC's soft target `y = r + γ(V̄(s', a') − α log π(a'|s'))` (Haarnoja et al.
    /// 2018, as Stable-Baselines3); the paper's agent does not bootstrap the entropy
    /// (Appendix A.2), hence the default `false`. Rules with targets in return units only.
    #[serde(default)]
    pub bootstrap_entropy: bool,
    pub actor: MlpShape,
    pub critic: MlpShape,
    /// Bins of HL-Gauss, atoms of C51 and two-hot.
    pub bins: usize,
    /// HL-Gauss σ as a multiple of the bin width (0.75, Farebrother et al. 2024).
    pub hl_gauss_sigma_ratio: f64,
    /// `[lo, hi]` of the HL-Gauss/C51/two-hot return support; absent: the value range
    /// `[−R₋, R₊]/(1 − γ)` of the environment's reward bounds.
    pub value_support: Option<[f64; 2]>,
    /// β-KL target concentration floor ν_floor (Section 4.6).
    pub nu_floor: f64,
    /// Adam step size for actor, critics and temperatures.
    pub learning_rate: f64,
    pub adam_eps: f64,
    /// Polyak rate τ of the target critics.
    pub tau: f64,
    /// Initial entropy temperature α.
    pub init_temperature: f64,
    /// Target entropy per action dimension (−0.5).
    pub target_entropy_per_dim: f64,
    /// Global gradient-norm clip; absent: none.
    pub grad_clip_norm: Option<f64>,
    /// Task-embedding width of multitask runs (96 on MT80).
    pub task_embedding_dim: usize,
    /// `f32`, `bf16` or `auto` matrix products in the dense layers (Appendix A.2's bf16
    /// forward pass; see [`MatmulPrecision`]).
    #[serde(default)]
    pub matmul_precision: MatmulPrecision,
    /// `true`: TD-MPC2's per-task discount from the episode length
    /// ([`crate::env::suites::tdmpc2_discount`], 0.95 on Meta-World, 0.99 on DMC) replaces
    /// `gamma` on a single-task run of a suite that defines one (an MT80 task); a
    /// multitask agent has one γ for its tasks and refuses it. The paper uses γ = 0.99 for
    /// every agent and task (Appendix A.3), hence the default `false`.
    #[serde(default)]
    pub task_discount: bool,
    /// Record the update once as a device graph and replay it (CUDA graphs on the `cuda`
    /// backend; ignored by backends without graphs; see [`crate::capture`]).
    #[serde(default)]
    pub capture_update: bool,
    /// Where a multitask agent poses its tasks (Definition 4.3): `per-task` (each task in
    /// its own reward bounds: its rewards carried into the set's range by the affine map
    /// that keeps `(R₋ + r)/(R₋ + R₊)`, for every rule; for TD that is per-task reward
    /// normalisation) or `union` (one construction over the union of the tasks' ranges,
    /// raw rewards for every rule); see [`crate::task_set::TaskSet::reward_map`]. Absent:
    /// `per-task` for the Ps⁺ rules and `union` for TD and the binned rules (the paper's
    /// agents), offline and online alike ([`crate::task_set::TaskSet::bounds`]). A new
    /// multitask run records the choice in its `config.toml`. Single-task runs have one
    /// task's bounds either way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task_bounds: Option<TaskBounds>,
    /// `[lo, hi]`: with `task_bounds = "per-task"`, the range a multitask set's rewards
    /// are carried into, which is also the critic's construction; absent, the union of the
    /// tasks' bounds. The map keeps every `(R₋ + r)/(R₋ + R₊)`, so Ps⁺ learns the same
    /// success function in any range and the binned rules a rescaled one; TD regresses
    /// values of this range's scale, so `[-1.0, 0.0]` is per-task normalisation to unit
    /// scale for tasks whose rewards are at most 0 ([`crate::task_set::TaskSet::posed_spec`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task_range: Option<[f64; 2]>,
    /// Where the critic's prediction starts: absent or `default`, the small output draw
    /// (Ps⁺ at `P = 0.5`, a binned rule at the middle of its support, TD at `V ≈ 0`);
    /// `value-zero`, every rule at `V = 0` as TD (output biases from
    /// [`crate::heads::Head::value_zero_outputs`]), the ablation of the bounded critics'
    /// early under-estimation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critic_output_init: Option<OutputInit>,
}

/// `agent.critic_output_init`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutputInit {
    /// The output layer's own draw.
    Default,
    /// The biases of a prediction `V = 0`.
    ValueZero,
}

/// `agent.task_bounds`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskBounds {
    /// Each task in its own `[−R₋, R₊]`, its rewards mapped into the set's range.
    PerTask,
    /// One construction over the union of the set's ranges; raw rewards.
    Union,
}

/// `train.protocol`: the batches each phase of a run draws (Appendix A.1), as the phases
/// of the loop's schedule (`run::schedule`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", try_from = "String")]
pub enum Protocol {
    /// Online replay only.
    Online,
    /// Every batch `offline_ratio` offline, the rest online (Ball et al. 2023).
    Rlpd,
    /// Offline batches for `offline_steps`, then online fine-tuning.
    OfflineOnline,
    /// The offline data only, no environment steps.
    Offline,
}

/// `train.task_sampling`: how a multitask batch draws the offline data's rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum TaskSampling {
    /// Uniform over the set's transitions (as TD-MPC2 samples its MT80 buffer).
    #[default]
    Uniform,
    /// A task uniformly, then one of its transitions.
    Stratified,
}

/// `agent.rule`: the value-learning rule, by name (its supports and constants are
/// resolved against the task when the agent is built, by `agent::resolve_rule`).
/// In the paper's order; two-hot, the lossless-binning control of Section 5.4, beside the
/// binned rules.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", try_from = "String")]
pub enum RuleName {
    Td,
    HlGauss,
    C51,
    TwoHot,
    #[serde(rename = "psplus")]
    PsPlus,
    #[serde(rename = "psplus-log")]
    PsPlusLog,
    #[serde(rename = "psplus-beta")]
    PsPlusBeta,
}

/// A choice key's values, its name and the one-line error for any other value.
macro_rules! choice {
    ($ty:ty, $key:literal, [$($variant:ident = $name:literal),+]) => {
        impl $ty {
            /// Every value as the config spells it, in order.
            pub const NAMES: &[&str] = &[$($name),+];

            /// The value as the config spells it.
            pub fn name(self) -> &'static str {
                match self { $(Self::$variant => $name),+ }
            }
        }
        impl std::str::FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($name => Ok(Self::$variant),)+
                    other => Err(format!(
                        "`{other}`: expected {} (the values of {})",
                        [$($name),+].join(", "),
                        $key
                    )),
                }
            }
        }
        impl TryFrom<String> for $ty {
            type Error = String;
            fn try_from(s: String) -> Result<Self, String> {
                s.parse()
            }
        }
        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
        impl PartialEq<&str> for $ty {
            fn eq(&self, other: &&str) -> bool {
                self.name() == *other
            }
        }
    };
}

choice!(
    RuleName,
    "agent.rule",
    [
        Td = "td",
        HlGauss = "hl-gauss",
        C51 = "c51",
        TwoHot = "two-hot",
        PsPlus = "psplus",
        PsPlusLog = "psplus-log",
        PsPlusBeta = "psplus-beta"
    ]
);
choice!(
    Protocol,
    "train.protocol",
    [
        Online = "online",
        Rlpd = "rlpd",
        OfflineOnline = "offline-online",
        Offline = "offline"
    ]
);
choice!(
    TaskSampling,
    "train.task_sampling",
    [Uniform = "uniform", Stratified = "stratified"]
);

impl AgentConfig {
    /// The first key whose value here differs from `other`'s: the key, this value, and
    /// `other`'s (`None` where it has none). A run keeps its agent for life, so a resume
    /// and a preset checked against a run both refuse the first difference.
    pub fn first_difference(
        &self,
        other: &AgentConfig,
    ) -> Result<Option<(String, toml::Value, Option<toml::Value>)>, String> {
        let table = |c: &AgentConfig| toml::Table::try_from(c).map_err(|e| e.to_string());
        let (mine, theirs) = (table(self)?, table(other)?);
        Ok(mine
            .into_iter()
            .find(|(k, v)| theirs.get(k) != Some(v))
            .map(|(k, v)| {
                let other = theirs.get(&k).cloned();
                (k, v, other)
            }))
    }

    /// γ of a run on a task whose suite gives it the discount `task_discount` (MT80's
    /// TD-MPC2 rule): `gamma` (Appendix A.3), unless `agent.task_discount` asks for the
    /// task's own.
    pub fn discount_on(&self, task_discount: Option<f64>) -> f64 {
        match task_discount {
            Some(g) if self.task_discount => g,
            _ => self.gamma,
        }
    }
}

/// `agent.critic_aggregation`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Aggregation {
    /// The members' mean (Appendix A.2; Table 1: "2 (mean aggregation)").
    #[default]
    Mean,
    /// The members' minimum: clipped double Q-learning (Fujimoto et al. 2018) as SAC and
    /// Stable-Baselines3 use it; only where the next-state quantity is a scalar.
    Min,
}

/// `agent.matmul_precision`. The paper's forward pass runs in bf16 (Appendix A.2);
/// `auto` (the paper presets' value) takes bf16 on the GPU backends (`cuda`, `tch-cuda`)
/// and f32 on the CPU ones, which have no bf16 matrix units (a bf16 product there is an
/// f32 product plus two casts). A run resolves `auto` when it starts and records the
/// precision it used in its `config.toml`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MatmulPrecision {
    #[default]
    F32,
    Bf16,
    Auto,
}

impl MatmulPrecision {
    /// The precision on the backend named `backend` (`successrl train --backend`).
    pub fn resolved(self, backend: &str) -> Self {
        match self {
            Self::Auto if matches!(backend, "cuda" | "tch-cuda") => Self::Bf16,
            Self::Auto => Self::F32,
            other => other,
        }
    }

    /// The dense layers' number format; `auto` must have been resolved first.
    pub fn precision(self) -> Result<Precision, String> {
        match self {
            Self::F32 => Ok(Precision::F32),
            Self::Bf16 => Ok(Precision::Bf16),
            Self::Auto => Err("agent.matmul_precision = \"auto\" is resolved against the \
                               backend when a run starts (MatmulPrecision::resolved)"
                .into()),
        }
    }
}

/// The training protocol and its bookkeeping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// `online` (replay only), `rlpd` (every batch half offline, half online),
    /// `offline-online` (offline batches for `offline_steps`, then online replay) or
    /// `offline` (no environment steps).
    pub protocol: Protocol,
    /// Gradient steps in all (one environment step per gradient step when online).
    pub total_steps: usize,
    /// Offline-only gradient steps before going online (`offline-online`).
    pub offline_steps: usize,
    /// Uniform-random actions before the first update.
    pub random_steps: usize,
    pub replay_capacity: usize,
    /// The offline dataset (a directory made by `successrl data import` or
    /// [`crate::dataset::writer`]); required by the offline protocols.
    pub offline_data: Option<String>,
    /// Share of each batch drawn from the offline data (`rlpd`: 0.5).
    pub offline_ratio: f64,
    pub eval_every: usize,
    pub eval_episodes: usize,
    /// Evaluation environments stepped at once (simulators run in parallel processes).
    pub eval_envs: usize,
    pub checkpoint_every: usize,
    /// Multitask batches: `uniform` over the set's transitions (as TD-MPC2 samples its
    /// MT80 buffer) or `stratified` (a task uniformly, then one of its transitions).
    #[serde(default)]
    pub task_sampling: TaskSampling,
    /// A training reward outside the task's `[−R₋, R₊]` stops the run, naming the step;
    /// `true` clips it into the range instead and counts it (`clipped_rewards`).
    pub clip_rewards: bool,
    /// Stochastic-actor episodes per task rolled out after every evaluation to measure the
    /// critic's calibration over training (`calibration.csv`; what `successrl calibrate`
    /// measures at the end); 0: off.
    #[serde(default)]
    pub calibration_episodes: usize,
    /// Those measurements keep only steps whose target leans on the critic's own tail by
    /// at most this weight (`γ^(T−t)`, as `calibrate --max-tail-weight`).
    #[serde(default = "one")]
    pub calibration_max_tail_weight: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub agent: AgentConfig,
    pub train: TrainConfig,
    /// Absent from a config file: the defaults (TensorBoard on, W&B off).
    #[serde(default)]
    pub log: LogConfig,
}

/// Where the metrics rows go besides `metrics.csv`/`metrics.jsonl` ([`crate::sinks`]).
/// These keys may change on resume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogConfig {
    /// TensorBoard event files in `RUN/tb/`. On by default: a few hundred bytes per
    /// evaluation, written in microseconds.
    #[serde(default = "yes")]
    pub tensorboard: bool,
    /// Weights & Biases through a Python sidecar (`wandb` in the simulator venv; project,
    /// name and mode from `WANDB_PROJECT`, `WANDB_NAME`, `WANDB_MODE`).
    #[serde(default)]
    pub wandb: bool,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            tensorboard: true,
            wandb: false,
        }
    }
}

fn yes() -> bool {
    true
}

fn one() -> f64 {
    1.0
}

/// The shipped presets (`configs/deep/*.toml`).
pub const PRESETS: [(&str, &str); 5] = [
    ("pendulum", include_str!("../../configs/deep/pendulum.toml")),
    ("d4rl", include_str!("../../configs/deep/d4rl.toml")),
    ("exorl", include_str!("../../configs/deep/exorl.toml")),
    ("mt80", include_str!("../../configs/deep/mt80.toml")),
    ("sb3", include_str!("../../configs/deep/sb3.toml")),
];

impl Config {
    /// A shipped preset by name.
    pub fn preset(name: &str) -> Result<Self, String> {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let names: Vec<_> = PRESETS.iter().map(|(n, _)| *n).collect();
            format!("unknown preset `{name}` (available: {})", names.join(", "))
        })?;
        Self::parse(text, &format!("preset {name}"))
    }

    /// Parses a complete config; `origin` names the text in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, String> {
        let config: Self = toml::from_str(text).map_err(|e| toml_error(origin, text, &e))?;
        config.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(config)
    }

    /// `overrides` (TOML, any subset of keys) laid over this config. Errors name the key
    /// (`origin: agent.batch_size: invalid type …`): the merged text's line numbers are
    /// not the user's ([`line_of`] finds the key in the user's own file).
    pub fn with_overrides(self, overrides: &str, origin: &str) -> Result<Self, String> {
        let base = toml::Table::try_from(&self).map_err(|e| e.to_string())?;
        let over: toml::Table =
            toml::from_str(overrides).map_err(|e| toml_error(origin, overrides, &e))?;
        let mut merged = base.clone();
        merge(&mut merged, over.clone());
        let config: Self =
            toml::Value::Table(merged)
                .try_into()
                .map_err(|e: toml::de::Error| {
                    let message = e.message().trim().replace('\n', " ");
                    match culprit(&base, &over) {
                        Some(key) => format!("{origin}: {key}: {message}"),
                        None => format!("{origin}: {message}"),
                    }
                })?;
        config.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(config)
    }

    /// Checks values that parse but cannot run, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let (a, t) = (&self.agent, &self.train);
        let positive = [
            ("agent.n_step", a.n_step),
            ("agent.batch_size", a.batch_size),
            ("agent.critics", a.critics),
            ("agent.actor.width", a.actor.width),
            ("agent.actor.depth", a.actor.depth),
            ("agent.critic.width", a.critic.width),
            ("agent.critic.depth", a.critic.depth),
            ("agent.bins", a.bins.saturating_sub(1)),
            ("train.replay_capacity", t.replay_capacity),
            ("train.total_steps", t.total_steps),
            ("train.eval_every", t.eval_every),
            ("train.eval_episodes", t.eval_episodes),
            ("train.eval_envs", t.eval_envs),
            ("train.checkpoint_every", t.checkpoint_every),
        ];
        for (key, v) in positive {
            if v == 0 && key != "agent.bins" {
                return Err(format!("{key} must be positive"));
            }
        }
        if a.bins.saturating_sub(1) == 0 {
            return Err(format!("agent.bins = {} must be at least 2", a.bins));
        }
        if !(0.0..1.0).contains(&a.gamma) {
            return Err(format!("agent.gamma must be in [0, 1), got {}", a.gamma));
        }
        if !(a.tau > 0.0 && a.tau <= 1.0) {
            return Err(format!("agent.tau must be in (0, 1], got {}", a.tau));
        }
        let w = t.calibration_max_tail_weight;
        if !(w > 0.0 && w <= 1.0) {
            return Err(format!(
                "train.calibration_max_tail_weight must be in (0, 1], got {w}"
            ));
        }
        for (key, v) in [
            ("agent.learning_rate", a.learning_rate),
            ("agent.adam_eps", a.adam_eps),
            ("agent.init_temperature", a.init_temperature),
            ("agent.hl_gauss_sigma_ratio", a.hl_gauss_sigma_ratio),
            ("agent.nu_floor", a.nu_floor),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("{key} must be positive and finite, got {v}"));
            }
        }
        if !a.target_entropy_per_dim.is_finite() {
            return Err(format!(
                "agent.target_entropy_per_dim must be finite, got {}",
                a.target_entropy_per_dim
            ));
        }
        // A negative norm would flip every clipped gradient; zero would freeze training.
        if let Some(c) = a.grad_clip_norm
            && !(c > 0.0 && c.is_finite())
        {
            return Err(format!(
                "agent.grad_clip_norm must be positive and finite (leave it out for no clip), got {c}"
            ));
        }
        // The offline protocol never fills the replay (its capacity may be a placeholder).
        let replay = t.protocol != Protocol::Offline;
        if replay && a.n_step >= t.replay_capacity {
            return Err(format!(
                "agent.n_step = {} must be below train.replay_capacity = {}",
                a.n_step, t.replay_capacity
            ));
        }
        if replay && t.replay_capacity < a.batch_size {
            return Err(format!(
                "train.replay_capacity = {} is below agent.batch_size = {}",
                t.replay_capacity, a.batch_size
            ));
        }
        if t.protocol == Protocol::OfflineOnline && t.offline_steps > t.total_steps {
            return Err(format!(
                "train.offline_steps = {} exceeds train.total_steps = {}",
                t.offline_steps, t.total_steps
            ));
        }
        if t.eval_envs > MAX_EVAL_ENVS {
            return Err(format!(
                "train.eval_envs = {}: at most {MAX_EVAL_ENVS} simulators are stepped at once",
                t.eval_envs
            ));
        }
        if a.rule == "psplus-beta" && a.n_step != 1 {
            return Err(format!(
                "agent.n_step = {}: the psplus-beta targets are 1-step (Appendix A.4)",
                a.n_step
            ));
        }
        if let Some([lo, hi]) = a.task_range
            && successrl_tabular::reward_range::RewardRange::new(lo, hi).is_err()
        {
            return Err(format!(
                "agent.task_range [{lo}, {hi}] must be finite with lo < hi"
            ));
        }
        if let Some([lo, hi]) = a.value_support
            && !(lo < hi && (hi - lo).is_finite())
        {
            return Err(format!(
                "agent.value_support [{lo}, {hi}] must be finite with lo < hi"
            ));
        }
        if t.protocol != Protocol::Online && t.offline_data.is_none() {
            return Err(format!(
                "train.protocol `{}` needs train.offline_data",
                t.protocol
            ));
        }
        if !(0.0..=1.0).contains(&t.offline_ratio) {
            return Err(format!(
                "train.offline_ratio must be in [0, 1], got {}",
                t.offline_ratio
            ));
        }
        self.check_memory(1, 1)
    }

    /// Refuses sizes whose networks, optimiser state, batch activations and replay need
    /// more memory than the machine has, naming the key that asks for most of it. The
    /// estimate is a lower bound (every layer counted once, f32), so a run it passes may
    /// still need more; `validate` calls it with 1-wide observations and actions.
    pub fn check_memory(&self, obs_dim: usize, action_dim: usize) -> Result<(), String> {
        let total = memory_estimate(self, obs_dim, action_dim);
        if successrl_tabular::memory::check("the agent", total).is_ok() {
            return Ok(());
        }
        // The culprit: the key whose reduction to 1 saves the most.
        let keys: [(&str, usize, Shrink); 10] = [
            ("agent.batch_size", self.agent.batch_size, |c| {
                c.agent.batch_size = 1
            }),
            ("agent.critics", self.agent.critics, |c| c.agent.critics = 1),
            ("agent.actor.width", self.agent.actor.width, |c| {
                c.agent.actor.width = 1
            }),
            ("agent.actor.depth", self.agent.actor.depth, |c| {
                c.agent.actor.depth = 1
            }),
            ("agent.critic.width", self.agent.critic.width, |c| {
                c.agent.critic.width = 1
            }),
            ("agent.critic.depth", self.agent.critic.depth, |c| {
                c.agent.critic.depth = 1
            }),
            ("agent.bins", self.agent.bins, |c| c.agent.bins = 2),
            (
                "agent.task_embedding_dim",
                self.agent.task_embedding_dim,
                |c| c.agent.task_embedding_dim = 1,
            ),
            ("train.replay_capacity", self.train.replay_capacity, |c| {
                c.train.replay_capacity = 1
            }),
            ("train.eval_episodes", self.train.eval_episodes, |c| {
                c.train.eval_episodes = 1
            }),
        ];
        let (key, value, _) = keys
            .iter()
            .map(|(key, value, shrink)| {
                let mut smaller = self.clone();
                shrink(&mut smaller);
                let rest = memory_estimate(&smaller, obs_dim, action_dim).unwrap_or(u128::MAX);
                (key, value, rest)
            })
            .min_by_key(|(_, _, rest)| *rest)
            .expect("keys are listed");
        let what = format!(
            "{key} = {value}: the agent (networks, Adam moments, batch activations, replay)"
        );
        successrl_tabular::memory::check(&what, total)
    }
}

/// Sets one size key of a config to its smallest value (see [`Config::check_memory`]).
type Shrink = fn(&mut Config);

/// Evaluation simulators stepped at once (each is a process on the bridge).
pub const MAX_EVAL_ENVS: usize = 1024;

/// A lower bound in bytes of what a run allocates (`None`: beyond 128-bit arithmetic):
/// f32 weights with gradients and both Adam moments (×4), target critics, one batch of
/// activations per layer kept for the backward pass, the replay rows a run of
/// `total_steps` can fill, and the evaluation returns. Multitask task embeddings count
/// one task.
fn memory_estimate(c: &Config, obs_dim: usize, action_dim: usize) -> Option<u128> {
    let (a, t) = (&c.agent, &c.train);
    let m = |x: u128, y: usize| x.checked_mul(y as u128);
    let add = |x: u128, y: u128| x.checked_add(y);
    // Weights and hidden units of one MLP.
    let mlp = |inputs: usize, outputs: usize, shape: MlpShape| -> Option<(u128, u128)> {
        let w = shape.width as u128;
        let hidden = shape.hidden_layers() as u128;
        let inner = w.checked_mul(w)?.checked_mul(hidden - 1)?;
        let weights = inner
            .checked_add(w.checked_mul(inputs as u128)?)?
            .checked_add(w.checked_mul(outputs as u128)?)?;
        Some((
            weights,
            w.checked_mul(hidden)?.checked_add(outputs as u128)?,
        ))
    };
    let critic_out = match a.rule.name() {
        "hl-gauss" | "c51" | "two-hot" => a.bins,
        _ => 2,
    };
    let (actor_w, actor_units) = mlp(obs_dim, 2 * action_dim, a.actor)?;
    let (critic_w, critic_units) = mlp(obs_dim + action_dim, critic_out, a.critic)?;
    // Online and target critics; weights, gradients and two Adam moments (×4) in f32.
    let critics_w = m(critic_w, a.critics)?.checked_mul(2)?;
    let state = m(add(actor_w, critics_w)?, 16)?;
    let units = add(actor_units, m(critic_units, a.critics)?.checked_mul(2)?)?;
    let activations = m(m(units, a.batch_size)?, 4)?;
    let rows = t.replay_capacity.min(t.total_steps.max(1));
    let replay = m(m(m(1, 2 * obs_dim + action_dim + 3)?, rows)?, 4)?;
    let evals = m(m(1, t.eval_episodes)?, 64)?;
    let embeddings = m(m(1, a.task_embedding_dim)?, 16)?;
    [state, activations, replay, evals, embeddings]
        .into_iter()
        .try_fold(0u128, |x, y| x.checked_add(y))
}

/// Command-line assignments `KEY=VALUE` (`agent.batch_size=64`, `train.protocol=rlpd`,
/// `agent.actor={width=64,depth=2}`) as one TOML layer for [`Config::with_overrides`]. VALUE
/// is read as a TOML value (number, boolean, array, inline table), and as a string when it
/// is not one, so paths and names need no quotes.
pub fn assignments(items: &[String]) -> Result<toml::Table, String> {
    let mut layer = toml::Table::new();
    for item in items {
        let (key, value) = item
            .split_once('=')
            .ok_or_else(|| format!("`{item}`: expected KEY=VALUE, e.g. agent.batch_size=64"))?;
        let path: Vec<&str> = key.trim().split('.').collect();
        if path.iter().any(|p| p.is_empty()) {
            return Err(format!("`{item}`: empty key part in `{key}`"));
        }
        // A number TOML cannot hold (beyond a 64-bit signed integer, or a float that
        // overflows to infinity) is named as such, not taken for a bare word or for inf.
        let number = looks_numeric(value.trim());
        let out_of_range = || {
            format!(
                "`{item}`: {} is out of range (a TOML integer is at most {}, a float must be \
                 finite)",
                value.trim(),
                i64::MAX
            )
        };
        let value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
            Ok(mut t) => {
                let v = t.remove("v").expect("the key just parsed");
                if number && v.as_float().is_some_and(|f| !f.is_finite()) {
                    return Err(out_of_range());
                }
                v
            }
            Err(_) if number => return Err(out_of_range()),
            Err(_) => toml::Value::String(value.to_string()),
        };
        let (last, parents) = path.split_last().expect("split gives one part");
        let mut table = &mut layer;
        for p in parents {
            let entry = table
                .entry(p.to_string())
                .or_insert_with(|| toml::Table::new().into());
            table = entry
                .as_table_mut()
                .ok_or_else(|| format!("`{item}`: `{p}` was given a value above"))?;
        }
        table.insert(last.to_string(), value);
    }
    Ok(layer)
}

/// Whether `v` is written as a decimal number (`12`, `-3.5`, `1e400`, `1_000`), whatever
/// its size.
fn looks_numeric(v: &str) -> bool {
    let digits = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit() || c == '_');
    let v = v.strip_prefix(['+', '-']).unwrap_or(v);
    let (mantissa, exponent) = match v.split_once(['e', 'E']) {
        Some((m, e)) => (m, Some(e.strip_prefix(['+', '-']).unwrap_or(e))),
        None => (v, None),
    };
    let mantissa = match mantissa.split_once('.') {
        Some((whole, fraction)) => digits(whole) && digits(fraction),
        None => digits(mantissa),
    };
    mantissa && exponent.is_none_or(digits)
}

/// A TOML error as one line, `origin: line N: message` (toml's own display spans several
/// lines with a source excerpt). A number TOML cannot hold is named as out of range, as
/// [`assignments`] names it on the command line (toml says "invalid type: integer … as
/// i128" for one beyond 64 bits and "floating-point number overflowed" for 1e400).
pub fn toml_error(origin: &str, text: &str, e: &toml::de::Error) -> String {
    let line = e
        .span()
        .and_then(|s| text.get(..s.start))
        .map(|before| before.matches('\n').count() + 1);
    let mut message = e.message().trim().replace('\n', " ");
    let too_big_integer = message.starts_with("invalid type: integer") && message.contains("i128");
    if too_big_integer || message.contains("number overflowed") {
        let written = e
            .span()
            .and_then(|s| text.get(s))
            .map(str::trim)
            .filter(|w| looks_numeric(w));
        message = format!(
            "{}is out of range (a TOML integer is at most {}, a float must be finite)",
            written.map(|w| format!("{w} ")).unwrap_or_default(),
            i64::MAX
        );
    }
    match line {
        Some(l) => format!("{origin}: line {l}: {message}"),
        None => format!("{origin}: {message}"),
    }
}

/// The first leaf key of `over` (`agent.critic.width`) that alone makes `base` fail to
/// read as a [`Config`].
fn culprit(base: &toml::Table, over: &toml::Table) -> Option<String> {
    fn leaves(t: &toml::Table, prefix: &str, out: &mut Vec<(String, toml::Table)>) {
        for (k, v) in t {
            let path = match prefix {
                "" => k.clone(),
                p => format!("{p}.{k}"),
            };
            match v {
                toml::Value::Table(inner) if !inner.is_empty() => leaves(inner, &path, out),
                _ => {
                    // The layer holding only this leaf.
                    let mut layer = toml::Table::new();
                    let parts: Vec<&str> = path.split('.').collect();
                    let (last, parents) = parts.split_last().expect("a key");
                    let mut at = &mut layer;
                    for p in parents {
                        at = at
                            .entry(p.to_string())
                            .or_insert_with(|| toml::Table::new().into())
                            .as_table_mut()
                            .expect("just made a table");
                    }
                    at.insert(last.to_string(), v.clone());
                    out.push((path, layer));
                }
            }
        }
    }
    let mut all = Vec::new();
    leaves(over, "", &mut all);
    all.into_iter().find_map(|(path, layer)| {
        let mut one = base.clone();
        merge(&mut one, layer);
        toml::Value::Table(one)
            .try_into::<Config>()
            .is_err()
            .then_some(path)
    })
}

/// The 1-based line of `key` (`agent.critic.width`: the `critic` key under `[agent]`, or
/// `agent.critic` / `critic.width` dotted) in a TOML file's text, if it is there.
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut section: Vec<String> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if let Some(h) = l.strip_prefix('[').and_then(|h| h.split(']').next()) {
            section = h.trim().split('.').map(|p| p.trim().to_string()).collect();
            continue;
        }
        let Some((lhs, _)) = l.split_once('=') else {
            continue;
        };
        let mut full: Vec<String> = section.clone();
        full.extend(
            lhs.trim()
                .split('.')
                .map(|p| p.trim().trim_matches('"').to_string()),
        );
        // The key itself, or a table above it given inline (`critic = { width = … }`).
        let n = full.len();
        if n <= parts.len() && full.iter().zip(&parts).all(|(a, b)| a == b) {
            return Some(i + 1);
        }
    }
    None
}

/// The first config key (`agent.…` or `train.…`) named in an error message.
pub fn key_in(message: &str) -> Option<&str> {
    message
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
        .find(|w| (w.starts_with("agent.") || w.starts_with("train.")) && w.len() > "agent.".len())
        .map(|w| w.trim_end_matches('.'))
}

/// Lays `over` into `base`, table by table (a key of `over` replaces the same key).
pub fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    /// Numbers TOML cannot hold are named as out of range; other words stay strings.
    #[test]
    fn assignments_name_numbers_out_of_range() {
        for bad in [
            "agent.batch_size=18446744073709551616",
            "agent.tau=1e400",
            "x=-1e999",
        ] {
            let e = assignments(&[bad.to_string()]).unwrap_err();
            assert!(e.contains("out of range"), "{e}");
        }
        let t = assignments(&["a.b=1.2.3".into(), "a.c=1e3".into(), "a.d=inf".into()]).unwrap();
        assert_eq!(t["a"]["b"].as_str(), Some("1.2.3"));
        assert_eq!(t["a"]["c"].as_float(), Some(1000.0));
        assert!(
            t["a"]["d"].as_float().is_some_and(f64::is_infinite),
            "inf as written"
        );
    }

    /// The same numbers in a config file are named as out of range, with the file's line.
    #[test]
    fn config_files_name_numbers_out_of_range() {
        for (text, written) in [
            (
                "[agent]\nbatch_size = 18446744073709551616\n",
                "18446744073709551616",
            ),
            ("[agent]\n\ntau = 1e400\n", "1e400"),
            ("x = -1e999", "-1e999"),
        ] {
            let e = toml::from_str::<toml::Table>(text).unwrap_err();
            let line = text.lines().position(|l| l.contains(written)).unwrap() + 1;
            let message = toml_error("c.toml", text, &e);
            assert!(
                message.starts_with(&format!("c.toml: line {line}: {written} is out of range")),
                "{message}"
            );
        }
    }

    /// Every rule name reads and writes as itself; another is one line naming the values.
    #[test]
    fn rule_names_read_and_write_as_themselves() {
        for name in RuleName::NAMES {
            let rule: RuleName = name.parse().unwrap();
            assert_eq!(rule.name(), *name);
            let text = toml::to_string(&Config {
                agent: AgentConfig {
                    rule,
                    ..Config::preset("pendulum").unwrap().agent
                },
                ..Config::preset("pendulum").unwrap()
            })
            .unwrap();
            assert!(text.contains(&format!("rule = \"{name}\"")), "{text}");
        }
        let e = "sarsa".parse::<RuleName>().unwrap_err();
        assert!(e.contains("`sarsa`") && e.contains("psplus-beta"), "{e}");
    }

    use super::*;

    /// The presets carry the paper's Tables 1–3 and the shared settings of Appendix A.3.
    #[test]
    fn presets_hold_the_paper_tables() {
        let rows = [
            // preset, batch, critics, n, actor, critic, bins, clip, protocol
            ("d4rl", 256, 2, 1, (512, 4), (512, 32), 51, None, "rlpd"),
            (
                "exorl",
                1024,
                1,
                4,
                (1024, 8),
                (1024, 8),
                51,
                Some(100.0),
                "offline-online",
            ),
            (
                "mt80",
                4096,
                1,
                4,
                (2048, 16),
                (2048, 16),
                204,
                Some(100.0),
                "offline",
            ),
        ];
        for (name, batch, critics, n, actor, critic, bins, clip, protocol) in rows {
            let c = Config::preset(name).unwrap();
            let a = &c.agent;
            assert_eq!(
                (a.batch_size, a.critics, a.n_step, a.bins, a.grad_clip_norm),
                (batch, critics, n, bins, clip),
                "{name}"
            );
            assert_eq!((a.actor.width, a.actor.depth), actor, "{name}");
            assert_eq!((a.critic.width, a.critic.depth), critic, "{name}");
            assert_eq!(c.train.protocol, protocol, "{name}");
            assert_eq!(
                (
                    a.learning_rate,
                    a.tau,
                    a.gamma,
                    a.init_temperature,
                    a.target_entropy_per_dim
                ),
                (3e-4, 0.005, 0.99, 1.0, -0.5),
                "{name}: Appendix A.3"
            );
        }
        let d4rl = Config::preset("d4rl").unwrap().train;
        assert_eq!((d4rl.total_steps, d4rl.offline_ratio), (2_000_000, 0.5));
        let exorl = Config::preset("exorl").unwrap().train;
        assert_eq!(
            (exorl.total_steps, exorl.offline_steps),
            (2_000_000, 1_000_000)
        );
        assert_eq!(Config::preset("mt80").unwrap().train.total_steps, 3_800_000);
        Config::preset("pendulum").unwrap();
    }

    /// Appendix A.3: γ = 0.99 for every agent, MT80 included; TD-MPC2's per-task rule
    /// (0.95 on Meta-World's 100-step episodes) only when asked for.
    #[test]
    fn mt80_discount_is_the_papers_unless_the_task_rule_is_asked_for() {
        let mt80 = Config::preset("mt80").unwrap().agent;
        let reach = crate::env::suites::find("mt80", "mw-reach").unwrap();
        assert_eq!(reach.discount, Some(0.95));
        assert!(!mt80.task_discount);
        assert_eq!(mt80.discount_on(reach.discount), 0.99);
        let per_task = AgentConfig {
            task_discount: true,
            ..mt80
        };
        assert_eq!(per_task.discount_on(reach.discount), 0.95);
        assert_eq!(
            per_task.discount_on(None),
            0.99,
            "suites without a task discount"
        );
    }

    /// The paper presets train with a bf16 forward pass on GPUs (Appendix A.2), f32 on CPU.
    #[test]
    fn paper_presets_take_bf16_on_gpu_backends_only() {
        for name in ["d4rl", "exorl", "mt80"] {
            let p = Config::preset(name).unwrap().agent.matmul_precision;
            assert_eq!(p, MatmulPrecision::Auto, "{name}");
            assert_eq!(p.resolved("cuda").precision(), Ok(Precision::Bf16));
            assert_eq!(p.resolved("tch-cuda").precision(), Ok(Precision::Bf16));
            assert_eq!(p.resolved("flex").precision(), Ok(Precision::F32));
            assert!(p.precision().is_err(), "unresolved auto is refused");
        }
        let forced = MatmulPrecision::F32.resolved("cuda");
        assert_eq!(forced, MatmulPrecision::F32, "an explicit choice stays");
    }

    #[test]
    fn overrides_replace_keys_and_unknown_keys_are_named() {
        let c = Config::preset("pendulum").unwrap();
        let c = c
            .with_overrides(
                "[agent]\nbatch_size = 64\ncritic = { width = 32, depth = 5 }\n",
                "o.toml",
            )
            .unwrap();
        assert_eq!(
            (
                c.agent.batch_size,
                c.agent.critic.width,
                c.agent.critic.depth
            ),
            (64, 32, 5)
        );
        assert_eq!(
            c.agent.actor.width, 64,
            "untouched keys keep the preset's values"
        );
        let err = c
            .clone()
            .with_overrides("[agent]\nbatch = 64\n", "o.toml")
            .unwrap_err();
        assert!(err.contains("o.toml") && err.contains("batch"), "{err}");
        let err = c
            .clone()
            .with_overrides("[agent]\ngamma = 1.0\n", "o.toml")
            .unwrap_err();
        assert!(err.contains("agent.gamma"), "{err}");
        let err = c
            .with_overrides("[train]\nprotocol = \"rlpd\"\n", "o.toml")
            .unwrap_err();
        assert!(err.contains("offline_data"), "{err}");
        assert!(Config::preset("atari").unwrap_err().contains("pendulum"));
    }

    #[test]
    fn command_line_assignments_are_typed_toml_or_strings() {
        let items = [
            "agent.batch_size=64",
            "agent.actor={width=32,depth=2}",
            "train.offline_data=data/d4rl/pen",
            "agent.grad_clip_norm=1e2",
            "agent.capture_update=true",
        ]
        .map(String::from);
        let layer = assignments(&items).unwrap();
        let text = toml::to_string(&layer).unwrap();
        let c = Config::preset("pendulum")
            .unwrap()
            .with_overrides(&text, "command line")
            .unwrap();
        assert_eq!((c.agent.batch_size, c.agent.actor.width), (64, 32));
        assert_eq!(c.train.offline_data.as_deref(), Some("data/d4rl/pen"));
        assert_eq!(c.agent.grad_clip_norm, Some(100.0));
        assert!(c.agent.capture_update);
        for bad in ["agent.batch_size", "agent..bins=3", "=3"] {
            let e = assignments(&[bad.to_string()]).unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
        let e = assignments(&["agent=1".into(), "agent.bins=3".into()]).unwrap_err();
        assert!(e.contains("agent.bins=3"), "{e}");
        let layer = assignments(&["agent.batch=3".into()]).unwrap();
        let e = Config::preset("pendulum")
            .unwrap()
            .with_overrides(&toml::to_string(&layer).unwrap(), "command line")
            .unwrap_err();
        assert!(e.contains("command line") && e.contains("batch"), "{e}");
    }
}
