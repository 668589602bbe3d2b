//! The update's host-made inputs: the batch, the noise of the two actor samples and the
//! rows' target entropies, written into the same device buffers every update.

use super::Agent;
use super::graph::Capture;
use super::population::joined;
use crate::heads::Segments;
use crate::noise::normal_values;
use crate::params::overwrite;
use crate::replay::Batch;
use burn::tensor::{Int, Tensor, TensorData};
use rand::Rng;

/// The host-made tensors of an update, written into the same device buffers every step
/// (a recorded update graph reads them there; see [`crate::params::overwrite`]).
#[derive(Default)]
pub(super) struct Inputs {
    /// Batch rows of the buffers.
    rows: usize,
    obs: Option<Tensor<2>>,
    action: Option<Tensor<2>>,
    next_obs: Option<Tensor<2>>,
    rewards: Option<Tensor<2>>,
    mask: Option<Tensor<2>>,
    terminal: Option<Tensor<1>>,
    task: Option<Tensor<1, Int>>,
    target_entropy: Option<Tensor<1>>,
    next_noise: Option<Tensor<2>>,
    noise: Option<Tensor<2>>,
    /// Per-row action masks (multitask agents with padded actions only).
    action_mask: Option<Tensor<2>>,
}

/// [`Inputs`] as the update reads them.
pub(super) struct BatchTensors {
    pub(super) obs: Tensor<2>,
    pub(super) action: Tensor<2>,
    pub(super) next_obs: Tensor<2>,
    pub(super) task: Tensor<1, Int>,
    pub(super) segments: Segments,
    pub(super) target_entropy: Tensor<1>,
    pub(super) next_noise: Tensor<2>,
    pub(super) noise: Tensor<2>,
    pub(super) action_mask: Option<Tensor<2>>,
}

impl Inputs {
    pub(super) fn tensors(&self) -> BatchTensors {
        fn get<T: Clone>(t: &Option<T>) -> T {
            t.clone().expect("Agent::feed runs first")
        }
        BatchTensors {
            obs: get(&self.obs),
            action: get(&self.action),
            next_obs: get(&self.next_obs),
            task: get(&self.task),
            segments: Segments {
                rewards: get(&self.rewards),
                mask: get(&self.mask),
                terminal: get(&self.terminal),
            },
            target_entropy: get(&self.target_entropy),
            next_noise: get(&self.next_noise),
            noise: get(&self.noise),
            action_mask: self.action_mask.clone(),
        }
    }
}

impl Agent {
    /// Writes the update's host-made inputs: the batch, the noise of the two actor samples
    /// and the rows' target entropies. A population's
    /// seeds are blocks of rows, their tasks numbered `seed·tasks + task` (the rows of
    /// the stacked temperatures and embeddings). Returns the names of the inputs not
    /// written into their own buffer ([`overwrite`]).
    pub(super) fn feed<R: Rng>(&mut self, batches: &[Batch], rngs: &mut [R]) -> Vec<&'static str> {
        let dev = self.device.clone();
        let tasks = self.target_entropy.len() as u32;
        for (g, b) in batches.iter().enumerate() {
            assert_eq!(b.rows, batches[0].rows, "the seeds' batches share a size");
            if let Some(t) = b.task.iter().find(|&&t| t >= tasks) {
                panic!("batch of seed {g}: task {t} out of range (the agent has {tasks} tasks)");
            }
        }
        let batch = joined(batches, tasks);
        let rows = batch.rows;
        // A recorded graph reads buffers of the shapes it was recorded with: a batch of
        // another size makes new buffers, so the update warms up and records again.
        if self.inputs.rows != rows && !matches!(self.capture, Capture::Off) {
            self.capture = Capture::initial(&self.config);
        }
        self.inputs.rows = rows;
        let i = &mut self.inputs;
        let mut copied = Vec::new();
        let mut note = |name, in_place: bool| {
            if !in_place {
                copied.push(name);
            }
        };
        let mat = |v: &[f32]| TensorData::new(v.to_vec(), [rows, v.len() / rows]);
        note("obs", overwrite(&mut i.obs, mat(&batch.obs), &dev));
        note("action", overwrite(&mut i.action, mat(&batch.action), &dev));
        note(
            "next_obs",
            overwrite(&mut i.next_obs, mat(&batch.next_obs), &dev),
        );
        note(
            "rewards",
            overwrite(&mut i.rewards, mat(&batch.rewards), &dev),
        );
        note("mask", overwrite(&mut i.mask, mat(&batch.mask), &dev));
        note(
            "terminal",
            overwrite(
                &mut i.terminal,
                TensorData::new(batch.terminal.clone(), [rows]),
                &dev,
            ),
        );
        let task: Vec<i64> = batch.task.iter().map(|&t| t as i64).collect();
        note(
            "task",
            overwrite(&mut i.task, TensorData::new(task, [rows]), &dev),
        );
        let entropy: Vec<f32> = batch
            .task
            .iter()
            .map(|&t| self.target_entropy[(t % tasks) as usize] as f32)
            .collect();
        note(
            "target_entropy",
            overwrite(
                &mut i.target_entropy,
                TensorData::new(entropy, [rows]),
                &dev,
            ),
        );
        if let Some(masks) = &self.action_masks {
            let a = self.action_dim;
            let per_row: Vec<f32> = batch
                .task
                .iter()
                .flat_map(|&t| {
                    let t = (t % tasks) as usize;
                    masks[t * a..(t + 1) * a].iter().copied()
                })
                .collect();
            note(
                "action_mask",
                overwrite(
                    &mut i.action_mask,
                    TensorData::new(per_row, [rows, a]),
                    &dev,
                ),
            );
        }
        // Drawn in the order the update uses them: next-state actions, then the actor's,
        // each seed from its own generator.
        let (per_seed, a) = (rows / self.seeds, self.action_dim);
        let (mut next_noise, mut noise) = (Vec::new(), Vec::new());
        for rng in rngs.iter_mut() {
            next_noise.extend(normal_values(per_seed * a, rng));
            noise.extend(normal_values(per_seed * a, rng));
        }
        note(
            "next_noise",
            overwrite(
                &mut i.next_noise,
                TensorData::new(next_noise, [rows, a]),
                &dev,
            ),
        );
        note(
            "noise",
            overwrite(&mut i.noise, TensorData::new(noise, [rows, a]), &dev),
        );
        copied
    }
}

#[cfg(test)]
mod tests {
    use super::Agent;
    use crate::config::Config;
    use crate::env::{Environment, pendulum::Pendulum};
    use crate::nets::MlpShape;
    use crate::replay::{Replay, Transition};
    use rand::{Rng, SeedableRng};

    /// After every update, of a one-task and a multitask agent and each rule, nothing but
    /// the agent references its inputs' and optimisers' host-written buffers, so the next
    /// batch and bias corrections are written in place, as a recorded update graph needs
    /// (it reads the buffers it was recorded with). A lookup detached from a tracked node,
    /// for one, would keep the task indices referenced from the autodiff graph.
    #[test]
    fn every_update_leaves_its_input_buffers_writable_in_place() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for rule in ["psplus", "c51"] {
            for dims in [&[1usize][..], &[1, 2, 3]] {
                let mut config = Config::preset("pendulum").unwrap();
                config.agent.rule = rule.parse().unwrap();
                config.agent.batch_size = 16;
                config.agent.actor = MlpShape::residual(8, 3);
                config.agent.critic = MlpShape::residual(8, 3);
                let mut spec = Pendulum::new().spec().clone();
                spec.action_dim = *dims.iter().max().unwrap();
                let mut replay = Replay::new(spec.obs_dim, spec.action_dim, 64);
                for i in 0..64 {
                    let obs: Vec<f32> = (0..spec.obs_dim).map(|_| rng.random()).collect();
                    let action = vec![0.5; spec.action_dim];
                    replay.push(Transition {
                        obs: &obs,
                        action: &action,
                        reward: -1.0,
                        next_obs: &obs,
                        terminated: false,
                        episode_end: i % 16 == 15,
                        task: (i % dims.len()) as u32,
                    });
                }
                let device = burn::tensor::Device::flex();
                let mut agent = Agent::new(&config.agent, &spec, dims, &device, &mut rng).unwrap();
                for step in 0..3 {
                    let batch = replay.sample(16, 1, &mut rng);
                    agent.update(&batch, &mut rng).unwrap();
                    // The next update's writes, as `Agent::launch` makes them.
                    let next = replay.sample(16, 1, &mut rng);
                    let mut copied = agent.feed(std::slice::from_ref(&next), &mut [rng.clone()]);
                    copied.extend(agent.schedule());
                    assert_eq!(
                        copied,
                        Vec::<&str>::new(),
                        "{rule}, {} task(s), after update {step}",
                        dims.len()
                    );
                }
            }
        }
    }
}
