//! The update of Appendix A.2, in the order it runs. [`Agent::launch_population`] writes
//! the batch and the noise into the update's input buffers (`inputs.rs`), sets each
//! optimiser's step and issues the update to the device (eagerly, or recorded once as a
//! graph and replayed: `graph.rs`); [`Agent::finish`] reads its results back in one read
//! (the host draws the next batch in between). The update itself,
//! `queue`, reads top to bottom as SAC does:
//!
//! 1. critic: the rule's loss on targets from the target critics at `a' ~ π(·|s')`
//!    (`critic_objective`), one Adam step;
//! 2. actor: the rule's readout at a reparameterised sample minus `α log π`, through the
//!    updated critics held fixed;
//! 3. temperature: the dual step on `α (H − H̄)` per task;
//! 4. target critics: Polyak averaging toward the online ones.

use super::graph::{Capture, by_value};
use super::inputs::BatchTensors;
use super::outputs::Outputs;
use super::population::{seed_means, total};
use super::{Agent, NonFinite, Pending, UpdateStats};
use crate::heads::{Head, Next, Target, combine};
use crate::params::{GradSquares, gradient_square_sum, polyak};
use crate::phase_marks::{self, Phase};
use crate::replay::Batch;
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Int, Tensor};
use rand::Rng;

impl Agent {
    /// One SAC-style update on `batch` (Appendix A.2): the host writes the batch and the
    /// noise into the update's fixed input buffers, the device runs the update
    /// (recorded once as a graph and replayed, with `agent.capture_update`; see
    /// [`crate::capture`]), and one read brings back the losses, gradient norms and
    /// statistics. A non-finite loss or gradient is found in that read, after the step: the
    /// error names the first one (critic loss, critic gradient, actor loss, actor gradient,
    /// temperature gradient, in update order) and the agent's state is then not usable (the
    /// training loop stops and keeps its last checkpoint).
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> Result<UpdateStats, NonFinite> {
        let stats =
            self.update_population(std::slice::from_ref(batch), std::slice::from_mut(rng))?;
        Ok(stats[0])
    }

    /// [`Agent::update`] of every seed of a population at once: seed `g` on `batches[g]`
    /// (all of one size) with noise from `rngs[g]`, drawn as its separate run would draw
    /// it. A non-finite value is named with its seed.
    pub fn update_population<R: Rng>(
        &mut self,
        batches: &[Batch],
        rngs: &mut [R],
    ) -> Result<Vec<UpdateStats>, NonFinite> {
        let pending = self.launch_population(batches, rngs);
        self.finish(pending)
    }

    /// [`Agent::update_population`] without its read: the batches and noise are written
    /// and the update is issued, and it returns as soon as the device has the work (a CPU
    /// backend may have done it all by then). The host can draw the next batch while the
    /// device runs this update; [`Agent::finish`] waits for it and reads its results. The
    /// generators are drawn from here, so launching, drawing the next batch, then finishing
    /// draws every number in the same order as updating one step at a time.
    pub fn launch_population<R: Rng>(&mut self, batches: &[Batch], rngs: &mut [R]) -> Pending {
        assert_eq!(batches.len(), self.seeds, "one batch per seed");
        assert_eq!(rngs.len(), self.seeds, "one generator per seed");
        let mut copied = self.feed(batches, rngs);
        copied.extend(self.schedule());
        // A buffer that could not be written in place leaves a recorded graph reading the
        // last update's values: updating without the graph is slower but right.
        if matches!(self.capture, Capture::Recorded(_)) && !copied.is_empty() {
            eprintln!(
                "warning: update graph dropped, updating without: the buffer(s) {} are still \
                 referenced elsewhere, so the graph would read stale values",
                copied.join(", ")
            );
            self.capture = Capture::Off;
        }
        let outputs = match std::mem::replace(&mut self.capture, Capture::Off) {
            Capture::Off => self.queue(false),
            Capture::WarmingUp(done) => {
                if done == crate::capture::TUNE_UPDATES {
                    crate::capture::prepare(&self.device);
                }
                let outputs = self.queue(true);
                self.capture = match done + 1 == crate::capture::UPDATES_BEFORE_RECORDING {
                    true => Capture::Record,
                    false => Capture::WarmingUp(done + 1),
                };
                outputs
            }
            Capture::Record => self.record(),
            Capture::Recorded(recorded) => self.replay(recorded),
        };
        Pending { outputs }
    }

    /// [`Agent::launch_population`] for a one-seed agent.
    pub fn launch(&mut self, batch: &Batch, rng: &mut impl Rng) -> Pending {
        self.launch_population(std::slice::from_ref(batch), std::slice::from_mut(rng))
    }

    /// Waits for a launched update and reads its results (one read), one entry per seed;
    /// the checks of [`Agent::update`].
    pub fn finish(&self, pending: Pending) -> Result<Vec<UpdateStats>, NonFinite> {
        self.read(pending.outputs)
    }

    /// Each optimiser's step count and bias corrections for the next update; the names of
    /// the corrections not written into their own buffer ([`crate::params::overwrite`]).
    pub(super) fn schedule(&mut self) -> Vec<&'static str> {
        let (lr, dev) = (self.config.learning_rate, self.device.clone());
        [
            ("critic_corrections", self.critic_opt.schedule(lr, &dev)),
            ("actor_corrections", self.actor_opt.schedule(lr, &dev)),
            (
                "temperature_corrections",
                self.temperature_opt.schedule(lr, &dev),
            ),
        ]
        .into_iter()
        .filter_map(|(name, in_place)| (!in_place).then_some(name))
        .collect()
    }

    /// The update itself, on the device only (no read, no host copy: it can be recorded).
    /// Modules are updated by value; with `keep` (warm-up and recording), parameters,
    /// moments and target critics stay in their buffers ([`crate::params::advance`]).
    pub(super) fn queue(&mut self, keep: bool) -> Outputs {
        let b = self.inputs.tensors();
        let clip = self.config.grad_clip_norm;
        let seeds = self.seeds;
        // Each seed's loss is its own batch mean; the population minimises their sum, so
        // each seed's parameters get exactly the gradient of its own loss.
        let means = |rows: Tensor<1>| seed_means(rows, seeds);

        // 1. Critic: the rule's loss on targets from the target critics.
        let device = b.obs.device();
        let mark = |phase| phase_marks::mark(phase, &device);
        mark(Phase::CriticLoss);
        let (critic_loss, value, target) = self.critic_objective(&b);
        // Only non-autodiff values outlive a backward pass: a graph still held would hold
        // the parameters too, and a parameter held twice is copied, not updated in place.
        let critic_loss_value = critic_loss.clone().inner();
        mark(Phase::CriticBackward);
        let grads = GradientsParams::from_grads(total(critic_loss).backward(), &self.online);
        mark(Phase::CriticStep);
        let critic_squares = by_value(&mut self.online, |online| {
            self.critic_opt.step(online, &grads, clip, keep)
        });
        drop(grads);

        // 2. Actor: maximise the readout at a reparameterised sample minus α log π.
        mark(Phase::ActorLoss);
        let obs_in = self.inputs(b.obs.clone(), &b.task, false);
        let sample = self
            .actor
            .sample(obs_in.clone(), b.noise, b.action_mask.as_ref());
        let frozen = self.online.critic.clone().no_grad();
        let readout = combine(
            frozen
                .forward(obs_in, sample.action)
                .into_iter()
                .map(|o| self.head.actor_readout(o)),
            self.config.critic_aggregation,
        );
        drop(frozen);
        let alpha = self.alpha_rows(&b.task);
        let entropy = sample.log_prob.clone().inner().neg();
        let actor_loss = means(sample.log_prob * alpha.clone() - readout);
        let actor_loss_value = actor_loss.clone().inner();
        mark(Phase::ActorBackward);
        let grads = GradientsParams::from_grads(total(actor_loss).backward(), &self.actor);
        mark(Phase::ActorStep);
        let actor_squares = by_value(&mut self.actor, |actor| {
            self.actor_opt.step(actor, &grads, clip, keep)
        });
        drop(grads);

        // 3. Temperature: the dual step on α (H − H̄) per task.
        mark(Phase::Temperature);
        let alpha_live = self
            .temperature
            .log_alpha
            .val()
            .exp()
            .select(0, b.task.clone());
        let temperature_loss = total(means(alpha_live * (entropy.clone() - b.target_entropy)));
        let grads = GradientsParams::from_grads(temperature_loss.backward(), &self.temperature);
        drop(temperature_loss);
        let temperature_squares = by_value(&mut self.temperature, |t| {
            self.temperature_opt.step(t, &grads, None, keep)
        });
        drop(grads);

        // 4. Polyak-averaged target critics.
        mark(Phase::Polyak);
        let tau = self.config.tau;
        by_value(&mut self.target, |target| {
            (polyak(target, &self.online.critic, tau, keep), ())
        });

        mark(Phase::Outputs);
        let mut scalars = vec![
            critic_loss_value,
            actor_loss_value,
            means(alpha),
            means(entropy),
            value,
        ];
        if let Target::Beta { at_floor, .. } = &target {
            scalars.push(means(at_floor.clone()));
        }
        Outputs {
            scalars: Tensor::cat(scalars, 0),
            squares: [critic_squares, actor_squares, temperature_squares],
        }
    }

    /// The critics' loss per seed (summed over members, each a batch mean), the mean
    /// readout `V̂(s, a)` per seed, and the target: targets from the target critics at
    /// `a' ~ π(·|s')`, combined over members by `critic_aggregation` (Appendix A.2: the
    /// mean) and, with `bootstrap_entropy`, with SAC's entropy bonus (the paper: none).
    fn critic_objective(&self, b: &BatchTensors) -> (Tensor<1>, Tensor<1>, Target) {
        let means = |rows: Tensor<1>| seed_means(rows, self.seeds);
        let next_in = self.inputs(b.next_obs.clone(), &b.task, false).inner();
        let next_sample = self.actor.valid().sample(
            next_in.clone(),
            b.next_noise.clone(),
            b.action_mask.as_ref(),
        );
        let mut next = Head::aggregate(
            self.target
                .forward(next_in, next_sample.action)
                .into_iter()
                .map(|out| self.head.next(out))
                .collect(),
            self.config.critic_aggregation,
        );
        // SAC's soft target: the next state's value carries its entropy bonus −α log π
        // (α before this update's temperature step); `resolve_rule` admits only rules
        // whose next-state quantity is a value, so `Next::Scalar` here is in return units.
        if self.config.bootstrap_entropy
            && let Next::Scalar(v) = next
        {
            next = Next::Scalar(v - self.alpha_rows(&b.task) * next_sample.log_prob);
        }
        let target = self.head.target(&b.segments, next);
        let obs_in = self.inputs(b.obs.clone(), &b.task, true);
        // Padded action dimensions reach the critic as zeros, whatever the data holds.
        let action = match &b.action_mask {
            Some(m) => b.action.clone() * m.clone(),
            None => b.action.clone(),
        };
        let outs = self.online.critic.forward(obs_in, action);
        let value = outs
            .iter()
            .map(|o| means(self.head.value(o.clone().inner())))
            .reduce(|a, b| a + b)
            .expect("an ensemble has members")
            .div_scalar(outs.len() as f64);
        let loss = outs
            .into_iter()
            .map(|o| means(self.head.loss(o, &target)))
            .reduce(|a, b| a + b)
            .expect("an ensemble has members");
        (loss, value, target)
    }

    /// `α` of each row's task (`[rows]`, outside the autodiff graph).
    fn alpha_rows(&self, task: &Tensor<1, Int>) -> Tensor<1> {
        self.temperature
            .log_alpha
            .val()
            .inner()
            .exp()
            .select(0, task.clone())
    }

    /// The update's results in one read, checked in update order (seed by seed).
    fn read(&self, outputs: Outputs) -> Result<Vec<UpdateStats>, NonFinite> {
        let rule = self.head.rule.name();
        let g = self.seeds;
        let fail = |seed: Option<usize>, tensor: String| NonFinite {
            rule,
            tensor: match seed {
                Some(seed) if g > 1 => format!("{tensor} (seed {seed})"),
                _ => tensor,
            },
        };
        let mut parts = vec![outputs.scalars];
        parts.extend(outputs.squares.iter().filter_map(|s| s.squares.clone()));
        let values = Tensor::cat(parts, 0)
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("float tensors read back as f32");
        let squares: usize = outputs.squares.iter().map(GradSquares::len).sum();
        // Scalars are `[quantity, seed]`.
        let (s, mut rest) = values.split_at(values.len() - squares);
        let scalar = |k: usize, seed: usize| s[k * g + seed];
        let mut norms = vec![vec![0.0; 3]; g];
        for (k, squares) in outputs.squares.iter().enumerate() {
            let (mine, others) = rest.split_at(squares.len());
            rest = others;
            if let Some(name) = ["critic loss", "actor loss"].get(k)
                && let Some(seed) = (0..g).find(|&seed| !scalar(k, seed).is_finite())
            {
                return Err(fail(Some(seed), name.to_string()));
            }
            let part = ["critic", "actor", "temperature"][k];
            let group_norms = squares
                .group_norms(mine)
                .map_err(|(path, seed)| fail(Some(seed), format!("{part} gradient ({path})")))?;
            for (seed, norm) in group_norms.into_iter().enumerate() {
                norms[seed][k] = norm;
            }
        }
        let floor = s.len() / g > 5;
        Ok((0..g)
            .map(|seed| UpdateStats {
                critic_loss: scalar(0, seed) as f64,
                actor_loss: scalar(1, seed) as f64,
                temperature: scalar(2, seed) as f64,
                entropy: scalar(3, seed) as f64,
                value: scalar(4, seed) as f64,
                critic_grad_norm: norms[seed][0],
                floor_fraction: if floor { scalar(5, seed) as f64 } else { 0.0 },
            })
            .collect())
    }

    /// `‖∇ L_critic‖` on `batch` (the critics' and the task embedding's parameters, before
    /// clipping) without updating anything: how hard this batch pulls on the shared
    /// critic. A multitask run reads it on one task's rows at a time to see the share of
    /// the critic's gradient each task gets. Noise is drawn from `rng` (a one-seed agent).
    pub fn critic_gradient_norm(&mut self, batch: &Batch, rng: &mut impl Rng) -> f64 {
        assert_eq!(self.seeds, 1, "a population's seeds are probed one by one");
        self.feed(std::slice::from_ref(batch), std::slice::from_mut(rng));
        let (loss, _, _) = self.critic_objective(&self.inputs.tensors());
        let grads = GradientsParams::from_grads(total(loss).backward(), &self.online);
        gradient_square_sum(&self.online, &grads).map_or(0.0, |sq| {
            let v: Vec<f32> = sq
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32");
            (v[0] as f64).sqrt()
        })
    }
}
