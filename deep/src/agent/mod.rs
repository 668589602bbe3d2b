//! The SAC-style agent of Appendix A.2: critics trained by the rule's loss on targets from
//! Polyak-averaged target critics (mean over the ensemble, entropy not bootstrapped), a
//! tanh-Gaussian actor ascending the rule's readout at a reparameterised sample, and a
//! dual temperature per task driving the entropy toward −0.5 per action dimension.
//! `agent.critic_aggregation = "min"` and `agent.bootstrap_entropy` turn it into SAC's
//! own update (Haarnoja et al. 2018) for comparisons with other implementations.
//!
//! Start reading at [`Agent::update`] (`update.rs`): the update's four steps in order,
//! critic, actor, temperature, target critics. This file builds an agent and acts with
//! it; `inputs.rs` writes the batch and noise into the buffers the update reads,
//! `graph.rs` records the update as a device graph and replays it, `population.rs` keeps
//! a population's seeds as blocks of one batch, and `state.rs` is what a checkpoint holds.

mod graph;
mod inputs;
mod outputs;
mod population;
mod state;
mod update;

use crate::actor::Actor;
use crate::config::{AgentConfig, RuleName};
use crate::critic::{Critic, TaskEmbedding};
use crate::env::EnvSpec;
use crate::heads::{Ctx, Head, Rule};
use crate::noise::normal_tensor;
use crate::params::Adam;
use burn::module::{Module, Param};
use burn::tensor::{Device, Int, Tensor, TensorData};
use graph::Capture;
use inputs::Inputs;
use rand::Rng;
use successrl_tabular::targets::{BinSupport, CategoricalSupport};

/// The trained critics with the (optional) task embedding they share with the actor.
#[derive(Module, Debug)]
pub struct Online {
    pub critic: Critic,
    pub embedding: Option<TaskEmbedding>,
}

/// `log α` per task.
#[derive(Module, Debug)]
pub struct Temperature {
    pub log_alpha: Param<Tensor<1>>,
}

/// A failed update: a loss or gradient that is not finite, named.
#[derive(Clone, Debug, PartialEq)]
pub struct NonFinite {
    pub rule: &'static str,
    pub tensor: String,
}

impl std::fmt::Display for NonFinite {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "rule {}: non-finite {}", self.rule, self.tensor)
    }
}

/// An update issued to the device whose results have not been read
/// ([`Agent::launch_population`]); [`Agent::finish`] reads them. Dropping it unread loses
/// the update's statistics and checks, not the update.
#[must_use = "an unread update's non-finite values go unnoticed: pass it to Agent::finish"]
pub struct Pending {
    outputs: outputs::Outputs,
}

/// Scalars of one update, for the metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    /// Mean `α` over the batch's tasks.
    pub temperature: f64,
    /// Batch estimate of the policy entropy `−E log π`.
    pub entropy: f64,
    /// Mean `V̂(s, a)` read from the critics at the batch.
    pub value: f64,
    pub critic_grad_norm: f64,
    /// β-KL: share of targets whose ν* sat at the floor (else 0).
    pub floor_fraction: f64,
}

/// Everything an agent learns, with its optimisers; or, as a population, everything
/// `seeds` independent agents learn, each seed's networks a block of one batched network
/// (population mode: one update trains every seed).
pub struct Agent {
    pub head: Head,
    pub config: AgentConfig,
    pub actor: Actor,
    pub online: Online,
    pub target: Critic,
    pub temperature: Temperature,
    pub actor_opt: Adam,
    pub critic_opt: Adam,
    pub temperature_opt: Adam,
    /// Target entropy per task (−0.5 × that task's action dimension).
    pub target_entropy: Vec<f64>,
    /// The padded action width every task acts in.
    pub action_dim: usize,
    /// Per task, 1 on its own action dimensions and 0 on the padding (`[tasks · A]`);
    /// `None` when every task uses all `A` dimensions (single-task agents).
    pub action_masks: Option<Vec<f32>>,
    /// Independent agents in this one (1 unless built by [`Agent::population`]).
    pub seeds: usize,
    /// The plain device (batches, target critic) and its autodiff twin (parameters).
    pub device: Device,
    pub train_device: Device,
    inputs: Inputs,
    capture: Capture,
}

/// The value-learning rules a deep agent trains with (`agent.rule`), in the paper's order;
/// two-hot, the lossless-binning control of Section 5.4, beside the binned rules.
/// (`RuleName::NAMES` as an array, for clap's value parser; a test keeps them equal.)
pub const RULES: [&str; 7] = [
    "td",
    "hl-gauss",
    "c51",
    "two-hot",
    "psplus",
    "psplus-log",
    "psplus-beta",
];

/// The rule of `config` on an environment with `spec` (supports from the reward range).
pub fn resolve_rule(config: &AgentConfig, spec: &EnvSpec) -> Result<Head, String> {
    let ctx = Ctx {
        gamma: config.gamma,
        range: spec.reward_range,
    };
    let [lo, hi] = config.value_support.unwrap_or([
        ctx.range.lo / (1.0 - ctx.gamma),
        ctx.range.hi / (1.0 - ctx.gamma),
    ]);
    let bad = |e: String| format!("agent.value_support: {e}");
    let rule = match config.rule {
        RuleName::Td => Rule::Td,
        RuleName::PsPlus => Rule::PsPlus,
        RuleName::PsPlusLog => Rule::PsPlusLog,
        RuleName::HlGauss => {
            let support = BinSupport::new(lo, hi, config.bins).map_err(|e| bad(e.to_string()))?;
            let sigma = support
                .sigma(config.hl_gauss_sigma_ratio)
                .map_err(|e| bad(e.to_string()))?;
            Rule::HlGauss { support, sigma }
        }
        RuleName::C51 => Rule::C51 {
            support: CategoricalSupport::new(lo, hi, config.bins)
                .map_err(|e| bad(e.to_string()))?,
        },
        // The atoms span HL-Gauss's range: the same [lo, hi], `bins` points on it.
        RuleName::TwoHot => Rule::TwoHot {
            support: CategoricalSupport::new(lo, hi, config.bins)
                .map_err(|e| bad(e.to_string()))?,
        },
        RuleName::PsPlusBeta => Rule::BetaKl {
            nu_floor: config.nu_floor,
        },
    };
    let head = Head::new(rule, ctx);
    head.check_aggregation(config.critic_aggregation)?;
    if config.bootstrap_entropy {
        head.check_entropy_bootstrap()?;
    }
    Ok(head)
}

impl Agent {
    /// A fresh agent for `tasks` tasks with the given per-task action dimensions (one task:
    /// no embedding), all weights drawn from `rng`.
    pub fn new(
        config: &AgentConfig,
        spec: &EnvSpec,
        task_action_dims: &[usize],
        device: &Device,
        rng: &mut impl Rng,
    ) -> Result<Self, String> {
        Self::population(
            config,
            spec,
            task_action_dims,
            device,
            std::slice::from_mut(rng),
        )
    }

    /// A population of `rngs.len()` independent agents, seed `g` initialised from
    /// `rngs[g]` exactly as [`Agent::new`] would (so seed `g` is the agent a separate run
    /// with that generator would train), updated together by [`Agent::update_population`].
    pub fn population<R: Rng>(
        config: &AgentConfig,
        spec: &EnvSpec,
        task_action_dims: &[usize],
        device: &Device,
        rngs: &mut [R],
    ) -> Result<Self, String> {
        let head = resolve_rule(config, spec)?;
        let seeds = rngs.len();
        if seeds == 0 {
            return Err("a population needs at least one seed".into());
        }
        let train_device = device.clone().autodiff();
        let tasks = task_action_dims.len();
        let embed = if tasks > 1 {
            config.task_embedding_dim
        } else {
            0
        };
        let (obs, act) = (spec.obs_dim + embed, spec.action_dim);
        let precision = config.matmul_precision.precision()?;
        // The critic's start (`agent.critic_output_init`), checked before any draw.
        let start = match config.critic_output_init {
            Some(crate::config::OutputInit::ValueZero) => Some(head.value_zero_outputs()?),
            _ => None,
        };
        let (mut actors, mut critics, mut embeddings) = (vec![], vec![], vec![]);
        for rng in rngs.iter_mut() {
            actors.push(Actor::new(
                obs,
                act,
                config.actor,
                precision,
                rng,
                &train_device,
            ));
            let mut critic = Critic::new(
                obs + act,
                head.outputs(),
                config.critics,
                config.critic,
                precision,
                rng,
                &train_device,
            );
            if let Some(bias) = &start {
                critic.set_output_bias(bias);
            }
            critics.push(critic);
            if tasks > 1 {
                embeddings.push(TaskEmbedding::new(tasks, embed, rng, &train_device));
            }
        }
        // One seed keeps its modules as drawn (no copy), so an agent is unchanged.
        let (actor, critic, embedding) = match seeds {
            1 => (actors.remove(0), critics.remove(0), embeddings.pop()),
            _ => (
                Actor::stack(actors),
                Critic::stack(critics),
                (tasks > 1).then(|| TaskEmbedding::stack(embeddings)),
            ),
        };
        if let Some(&d) = task_action_dims.iter().find(|&&d| d == 0 || d > act) {
            return Err(format!(
                "a task's action dimension {d} must be in 1..={act} (the padded width)"
            ));
        }
        let action_masks = task_action_dims.iter().any(|&d| d < act).then(|| {
            task_action_dims
                .iter()
                .flat_map(|&d| (0..act).map(move |i| if i < d { 1.0 } else { 0.0 }))
                .collect()
        });
        let log_alpha = config.init_temperature.ln() as f32;
        let temperature = Temperature {
            log_alpha: Param::from_data(
                TensorData::new(vec![log_alpha; seeds * tasks], [seeds * tasks]),
                &train_device,
            ),
        };
        let adam = Adam::with_eps(config.adam_eps).grouped(seeds);
        Ok(Self {
            head,
            target: critic.valid(),
            online: Online { critic, embedding },
            actor,
            temperature,
            actor_opt: adam.clone(),
            critic_opt: adam.clone(),
            temperature_opt: adam,
            target_entropy: task_action_dims
                .iter()
                .map(|&d| config.target_entropy_per_dim * d as f64)
                .collect(),
            action_dim: act,
            action_masks,
            seeds,
            config: config.clone(),
            device: device.clone(),
            train_device,
            inputs: Inputs::default(),
            capture: Capture::initial(config),
        })
    }

    /// Network inputs `[B, obs (+ embedding)]`; the embedding enters the actor detached.
    fn inputs(&self, obs: Tensor<2>, tasks: &Tensor<1, Int>, trainable: bool) -> Tensor<2> {
        match &self.online.embedding {
            None => obs,
            Some(e) => {
                let e = match trainable {
                    true => e.lookup(tasks.clone()),
                    false => e.lookup_fixed(tasks.clone()),
                };
                Tensor::cat(vec![obs, e], 1)
            }
        }
    }

    /// Deterministic actions `tanh(μ(s))` `[rows × A]` for observations `[rows × O]` (a
    /// one-seed agent; a population does not act).
    pub fn act_deterministic(&self, obs: &[f32], task: u32) -> Vec<f32> {
        let x = self.observation_tensor(obs, task);
        let mask = self.task_mask(task);
        to_vec(self.actor.valid().mode(x, mask.as_ref()))
    }

    /// A stochastic action for one observation (exploration), noise from `rng` (a
    /// one-seed agent).
    pub fn act(&self, obs: &[f32], task: u32, rng: &mut impl Rng) -> Vec<f32> {
        let x = self.observation_tensor(obs, task);
        let noise = normal_tensor(1, self.action_dim, rng, &self.device);
        let mask = self.task_mask(task);
        to_vec(self.actor.valid().sample(x, noise, mask.as_ref()).action)
    }

    /// The online critics' success probability `P̂(s⁺|s, a)` at each row of `obs`
    /// `[rows × O]` and `actions` `[rows × A]` of `task` (a one-seed agent): each member's
    /// [`Head::success`] (Theorem 4.4 for the value critics), averaged over the ensemble as
    /// the targets average it (Appendix A.2; for every rule the mean of the members'
    /// success equals the success readout of their aggregated next-state quantity).
    /// Padded action dimensions reach the critic as zeros, as in the update.
    pub fn critic_success(&self, obs: &[f32], actions: &[f32], task: u32) -> Vec<f64> {
        assert_eq!(self.seeds, 1, "a population of agents has no single critic");
        let a = self.action_dim;
        let rows = actions.len() / a;
        assert_eq!(
            actions.len(),
            rows * a,
            "actions are rows of the action width"
        );
        if rows == 0 {
            return Vec::new();
        }
        let x = Tensor::<2>::from_data(
            TensorData::new(obs.to_vec(), [rows, obs.len() / rows]),
            &self.device,
        );
        let tasks = Tensor::<1, Int>::from_data(
            TensorData::new(vec![task as i64; rows], [rows]),
            &self.device,
        );
        let x = self.inputs(x, &tasks, false).inner();
        let mut action =
            Tensor::<2>::from_data(TensorData::new(actions.to_vec(), [rows, a]), &self.device);
        if let Some(mask) = self.task_mask(task) {
            action = action * mask.repeat_dim(0, rows);
        }
        let members = self.online.critic.valid().forward(x, action);
        let n = members.len() as f64;
        let mean = members
            .into_iter()
            .map(|out| self.head.success(out))
            .reduce(|a, b| a + b)
            .expect("an ensemble has members")
            .div_scalar(n);
        mean.into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("float tensors read back as f32")
            .into_iter()
            .map(f64::from)
            .collect()
    }

    /// `[1, A]`: the action mask of `task`, if the agent has masks.
    fn task_mask(&self, task: u32) -> Option<Tensor<2>> {
        let a = self.action_dim;
        self.action_masks.as_ref().map(|m| {
            let t = task as usize;
            Tensor::from_data(
                TensorData::new(m[t * a..(t + 1) * a].to_vec(), [1, a]),
                &self.device,
            )
        })
    }

    fn observation_tensor(&self, obs: &[f32], task: u32) -> Tensor<2> {
        // Training loops act with one-seed agents; a population (so far) only updates.
        assert_eq!(self.seeds, 1, "a population of agents has no single action");
        let rows = 1;
        let x = Tensor::<2>::from_data(
            TensorData::new(obs.to_vec(), [rows, obs.len()]),
            &self.device,
        );
        let tasks =
            Tensor::<1, Int>::from_data(TensorData::new(vec![task as i64], [rows]), &self.device);
        self.inputs(x, &tasks, false).inner()
    }
}

fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensors read back as f32")
}

#[cfg(test)]
mod tests {
    /// The CLI's `--rule` values are the config's rule names.
    #[test]
    fn the_rules_are_the_configs_rule_names() {
        assert_eq!(super::RULES, crate::config::RuleName::NAMES);
    }
}
