//! The SAC-style agent of Appendix A.2: critics trained by the rule's loss on targets from
//! Polyak-averaged target critics (mean over the ensemble, entropy not bootstrapped), a
//! tanh-Gaussian actor ascending the rule's readout at a reparameterised sample, and a
//! dual temperature per task driving the entropy toward −0.5 per action dimension.

use crate::actor::Actor;
use crate::config::AgentConfig;
use crate::critic::{Critic, TaskEmbedding};
use crate::env::EnvSpec;
use crate::heads::{Ctx, Head, Rule, Segments, Target};
use crate::noise::normal_tensor;
use crate::params::{Adam, NamedTensor, first_non_finite, load, polyak, snapshot};
use crate::replay::Batch;
use burn::module::{Module, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Int, Tensor, TensorData};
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

/// Everything an agent learns, with its optimisers.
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
    pub action_dim: usize,
    /// The plain device (batches, target critic) and its autodiff twin (parameters).
    pub device: Device,
    pub train_device: Device,
}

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
    let rule = match config.rule.as_str() {
        "td" => Rule::Td,
        "psplus" => Rule::PsPlus,
        "psplus-log" => Rule::PsPlusLog,
        "hl-gauss" => {
            let support = BinSupport::new(lo, hi, config.bins).map_err(|e| bad(e.to_string()))?;
            let sigma = support
                .sigma(config.hl_gauss_sigma_ratio)
                .map_err(|e| bad(e.to_string()))?;
            Rule::HlGauss { support, sigma }
        }
        "c51" => Rule::C51 {
            support: CategoricalSupport::new(lo, hi, config.bins)
                .map_err(|e| bad(e.to_string()))?,
        },
        // Parsed like the others; `Head::new` is the one place that refuses it.
        "two-hot" => Rule::TwoHot {
            support: CategoricalSupport::new(lo, hi, config.bins)
                .map_err(|e| bad(e.to_string()))?,
        },
        "psplus-beta" => Rule::BetaKl {
            nu_floor: config.nu_floor,
        },
        other => {
            return Err(format!(
                "unknown rule `{other}` (td, hl-gauss, c51, psplus, psplus-log, psplus-beta)"
            ));
        }
    };
    Head::new(rule, ctx)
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
        let head = resolve_rule(config, spec)?;
        let train_device = device.clone().autodiff();
        let tasks = task_action_dims.len();
        let embed = if tasks > 1 {
            config.task_embedding_dim
        } else {
            0
        };
        let (obs, act) = (spec.obs_dim + embed, spec.action_dim);
        let precision = config.matmul_precision;
        let actor = Actor::new(obs, act, config.actor, precision, rng, &train_device);
        let critic = Critic::new(
            obs + act,
            head.outputs(),
            config.critics,
            config.critic,
            precision,
            rng,
            &train_device,
        );
        let embedding = (tasks > 1).then(|| TaskEmbedding::new(tasks, embed, rng, &train_device));
        let log_alpha = config.init_temperature.ln() as f32;
        let temperature = Temperature {
            log_alpha: Param::from_data(
                TensorData::new(vec![log_alpha; tasks], [tasks]),
                &train_device,
            ),
        };
        let adam = Adam::with_eps(config.adam_eps);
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
            config: config.clone(),
            device: device.clone(),
            train_device,
        })
    }

    /// Network inputs `[B, obs (+ embedding)]`; the embedding enters the actor detached.
    fn inputs(&self, obs: Tensor<2>, tasks: &Tensor<1, Int>, trainable: bool) -> Tensor<2> {
        match &self.online.embedding {
            None => obs,
            Some(e) => {
                let e = e.lookup(tasks.clone());
                let e = if trainable { e } else { e.inner() };
                Tensor::cat(vec![obs, e], 1)
            }
        }
    }

    /// One SAC-style update on `batch` (Appendix A.2). A non-finite loss or gradient is
    /// returned as an error before its step is applied (the steps before it in this
    /// update stay applied; the training loop then stops and keeps its last checkpoint).
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> Result<UpdateStats, NonFinite> {
        let dev = self.device.clone();
        let rows = batch.rows;
        let b = BatchTensors::new(batch, &dev);
        let rule = self.head.rule.name();
        let fail = |tensor: &str| NonFinite {
            rule,
            tensor: tensor.to_string(),
        };

        // 1. Critic: targets from the target critics at a' ~ π(·|s'), mean over members.
        let next_in = self.inputs(b.next_obs.clone(), &b.task, false).inner();
        let next_noise = normal_tensor(rows, self.action_dim, rng, &dev);
        let next_action = self
            .actor
            .valid()
            .sample(next_in.clone(), next_noise)
            .action;
        let next = Head::aggregate(
            self.target
                .forward(next_in, next_action)
                .into_iter()
                .map(|out| self.head.next(out))
                .collect(),
        );
        let target = self.head.target(&b.segments, next);
        let obs_in = self.inputs(b.obs.clone(), &b.task, true);
        let outs = self.online.critic.forward(obs_in, b.action.clone());
        let value = outs
            .iter()
            .map(|o| self.head.value(o.clone().inner()).mean())
            .reduce(|a, b| a + b)
            .expect("an ensemble has members")
            .div_scalar(outs.len() as f64);
        let critic_loss = outs
            .into_iter()
            .map(|o| self.head.loss(o, &target).mean())
            .reduce(|a, b| a + b)
            .expect("an ensemble has members");
        // Values are read after the backward pass is queued, so a device does not idle
        // while the host waits (each read is a synchronisation).
        let critic_loss_read = critic_loss.clone();
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.online);
        let critic_loss_value = scalar(&critic_loss_read);
        if !critic_loss_value.is_finite() {
            return Err(fail("critic loss"));
        }
        let lr = self.config.learning_rate;
        let clip = self.config.grad_clip_norm;
        let (online, critic_grad_norm) = self
            .critic_opt
            .step(&self.online, &grads, lr, clip)
            .map_err(|path| fail(&format!("critic gradient ({path})")))?;
        self.online = online;

        // 2. Actor: maximise the readout at a reparameterised sample minus α log π.
        let obs_in = self.inputs(b.obs.clone(), &b.task, false);
        let noise = normal_tensor(rows, self.action_dim, rng, &dev);
        let sample = self.actor.sample(obs_in.clone(), noise);
        let frozen = self.online.critic.clone().no_grad();
        let readout = frozen
            .forward(obs_in, sample.action)
            .into_iter()
            .map(|o| self.head.actor_readout(o))
            .reduce(|a, b| a + b)
            .expect("an ensemble has members")
            .div_scalar(self.config.critics as f64);
        let alpha = self
            .temperature
            .log_alpha
            .val()
            .inner()
            .exp()
            .select(0, b.task.clone());
        let actor_loss = (sample.log_prob.clone() * alpha.clone() - readout).mean();
        let actor_loss_read = actor_loss.clone();
        let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
        let actor_loss_value = scalar(&actor_loss_read);
        if !actor_loss_value.is_finite() {
            return Err(fail("actor loss"));
        }
        self.actor = self
            .actor_opt
            .step(&self.actor, &grads, lr, clip)
            .map_err(|path| fail(&format!("actor gradient ({path})")))?
            .0;

        // 3. Temperature: the dual step on α (H − H̄) per task.
        let entropy = sample.log_prob.inner().neg();
        let target_entropy = Tensor::<1>::from_data(
            TensorData::new(
                batch
                    .task
                    .iter()
                    .map(|&t| self.target_entropy[t as usize] as f32)
                    .collect::<Vec<_>>(),
                [rows],
            ),
            &dev,
        );
        let alpha_live = self
            .temperature
            .log_alpha
            .val()
            .exp()
            .select(0, b.task.clone());
        let temperature_loss = (alpha_live * (entropy.clone() - target_entropy)).mean();
        let grads = GradientsParams::from_grads(temperature_loss.backward(), &self.temperature);
        self.temperature = self
            .temperature_opt
            .step(&self.temperature, &grads, lr, None)
            .map_err(|path| fail(&format!("temperature gradient ({path})")))?
            .0;

        // 4. Polyak-averaged target critics.
        self.target = polyak(self.target.clone(), &self.online.critic, self.config.tau);

        // The statistics in one read.
        let mut stats = vec![alpha.mean(), entropy.mean(), value];
        if let Target::Beta { at_floor, .. } = &target {
            stats.push(at_floor.clone().mean());
        }
        let stats = Tensor::cat(stats, 0)
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("float tensors read back as f32");
        Ok(UpdateStats {
            critic_loss: critic_loss_value,
            actor_loss: actor_loss_value,
            temperature: stats[0] as f64,
            entropy: stats[1] as f64,
            value: stats[2] as f64,
            critic_grad_norm,
            floor_fraction: stats.get(3).map_or(0.0, |&f| f as f64),
        })
    }

    /// Deterministic actions `tanh(μ(s))` `[rows × A]` for observations `[rows × O]`.
    pub fn act_deterministic(&self, obs: &[f32], task: u32) -> Vec<f32> {
        let x = self.observation_tensor(obs, task);
        to_vec(self.actor.valid().mode(x))
    }

    /// A stochastic action for one observation (exploration), noise from `rng`.
    pub fn act(&self, obs: &[f32], task: u32, rng: &mut impl Rng) -> Vec<f32> {
        let x = self.observation_tensor(obs, task);
        let noise = normal_tensor(1, self.action_dim, rng, &self.device);
        to_vec(self.actor.valid().sample(x, noise).action)
    }

    fn observation_tensor(&self, obs: &[f32], task: u32) -> Tensor<2> {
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

/// The parts of an agent a checkpoint holds, by prefix.
const PARTS: [&str; 7] = [
    "actor",
    "online",
    "target",
    "temperature",
    "adam.actor",
    "adam.critic",
    "adam.temperature",
];

impl Agent {
    /// Every learned tensor (`part/path`): networks, target critics, temperatures and
    /// Adam moments.
    pub fn snapshot(&self) -> Vec<NamedTensor> {
        let parts = [
            snapshot(&self.actor),
            snapshot(&self.online),
            snapshot(&self.target),
            snapshot(&self.temperature),
            self.actor_opt.snapshot(),
            self.critic_opt.snapshot(),
            self.temperature_opt.snapshot(),
        ];
        PARTS
            .iter()
            .zip(parts)
            .flat_map(|(prefix, tensors)| {
                tensors.into_iter().map(move |mut t| {
                    t.path = format!("{prefix}/{}", t.path);
                    t
                })
            })
            .collect()
    }

    /// `part/path` of the first parameter holding a NaN or an infinity, if any.
    pub fn first_non_finite_parameter(&self) -> Option<String> {
        let parts = [
            ("actor", first_non_finite(&self.actor)),
            ("online", first_non_finite(&self.online)),
            ("target", first_non_finite(&self.target)),
            ("temperature", first_non_finite(&self.temperature)),
        ];
        parts
            .into_iter()
            .find_map(|(part, path)| path.map(|p| format!("{part}/{p}")))
    }

    /// Adam step counts (actor, critic, temperature).
    pub fn adam_steps(&self) -> [u64; 3] {
        [
            self.actor_opt.steps,
            self.critic_opt.steps,
            self.temperature_opt.steps,
        ]
    }

    /// Loads a [`Agent::snapshot`] into an agent built from the same config.
    pub fn restore(
        &mut self,
        tensors: Vec<NamedTensor>,
        adam_steps: [u64; 3],
    ) -> Result<(), String> {
        let mut parts: Vec<Vec<NamedTensor>> = vec![Vec::new(); PARTS.len()];
        for mut t in tensors {
            let (prefix, rest) = t
                .path
                .split_once('/')
                .ok_or_else(|| format!("checkpoint tensor `{}` has no part prefix", t.path))?;
            let i = PARTS
                .iter()
                .position(|p| *p == prefix)
                .ok_or_else(|| format!("checkpoint tensor `{}`: unknown part", t.path))?;
            t.path = rest.to_string();
            parts[i].push(t);
        }
        let named = |i: usize, e: String| format!("{}: {e}", PARTS[i]);
        self.actor = load(self.actor.clone(), &parts[0]).map_err(|e| named(0, e))?;
        self.online = load(self.online.clone(), &parts[1]).map_err(|e| named(1, e))?;
        self.target = load(self.target.clone(), &parts[2]).map_err(|e| named(2, e))?;
        self.temperature = load(self.temperature.clone(), &parts[3]).map_err(|e| named(3, e))?;
        let dev = self.device.clone();
        self.actor_opt
            .restore(adam_steps[0], &parts[4], &dev)
            .map_err(|e| named(4, e))?;
        self.critic_opt
            .restore(adam_steps[1], &parts[5], &dev)
            .map_err(|e| named(5, e))?;
        self.temperature_opt
            .restore(adam_steps[2], &parts[6], &dev)
            .map_err(|e| named(6, e))?;
        Ok(())
    }
}

/// A batch as tensors on the plain device.
struct BatchTensors {
    obs: Tensor<2>,
    action: Tensor<2>,
    next_obs: Tensor<2>,
    task: Tensor<1, Int>,
    segments: Segments,
}

impl BatchTensors {
    fn new(b: &Batch, dev: &Device) -> Self {
        let rows = b.rows;
        let mat = |v: &Vec<f32>| {
            let cols = v.len() / rows;
            Tensor::<2>::from_data(TensorData::new(v.clone(), [rows, cols]), dev)
        };
        Self {
            obs: mat(&b.obs),
            action: mat(&b.action),
            next_obs: mat(&b.next_obs),
            task: Tensor::from_data(
                TensorData::new(b.task.iter().map(|&t| t as i64).collect::<Vec<_>>(), [rows]),
                dev,
            ),
            segments: Segments {
                rewards: mat(&b.rewards),
                mask: mat(&b.mask),
                terminal: Tensor::from_data(TensorData::new(b.terminal.clone(), [rows]), dev),
            },
        }
    }
}

fn scalar(t: &Tensor<1>) -> f64 {
    t.clone().into_scalar::<f32>() as f64
}

fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensors read back as f32")
}
