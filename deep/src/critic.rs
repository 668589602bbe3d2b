//! Critic ensembles (Appendix A.3: 2 members with mean aggregation on D4RL, 1 on ExORL
//! and MT80) and the learnable task embedding of the multitask protocol (96-d, ‖e‖₂ ≤ 1).

use crate::nets::{Mlp, MlpShape, Precision};
use burn::module::{Module, Param};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;

/// `members` independent residual MLPs on `[s, a]`, each with the rule's raw outputs,
/// evaluated as one batched network (one product per layer for the whole ensemble); in a
/// population of seeds, every seed's ensemble in one network.
#[derive(Module, Debug)]
pub struct Critic {
    net: Mlp,
    /// Members per seed (the ensemble size); the network has `seeds × ensemble`.
    #[module(skip)]
    ensemble: usize,
}

impl Critic {
    pub fn new(
        inputs: usize,
        outputs: usize,
        members: usize,
        shape: MlpShape,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            net: Mlp::new(members, inputs, outputs, shape, precision, rng, device),
            ensemble: members,
        }
    }

    /// Every member's output bias ([`Mlp::set_output_bias`]).
    pub fn set_output_bias(&mut self, bias: &[f32]) {
        self.net.set_output_bias(bias);
    }

    /// The seeds' critics (each of one ensemble size and shape) as one population critic.
    pub fn stack(critics: Vec<Self>) -> Self {
        assert!(!critics.is_empty(), "stacking needs at least one critic");
        let ensemble = critics[0].ensemble;
        assert!(
            critics.iter().all(|c| c.ensemble == ensemble),
            "stacked critics share an ensemble size"
        );
        Self {
            net: Mlp::stack(critics.into_iter().map(|c| c.net).collect()),
            ensemble,
        }
    }

    /// Raw outputs `[G·B, K]` of each ensemble member at `(x, a)` (`[G·B, ·]`, the `g`-th
    /// block of `B` rows for seed `g` of `G`; one seed: `G = 1`).
    pub fn forward(&self, x: Tensor<2>, action: Tensor<2>) -> Vec<Tensor<2>> {
        let seeds = self.net.members() / self.ensemble;
        let out = self
            .net
            .forward_grouped(Tensor::cat(vec![x, action], 1), seeds);
        let [_, b, k] = out.dims();
        if seeds == 1 {
            return (0..self.ensemble)
                .map(|e| out.clone().narrow(0, e, 1).reshape([b, k]))
                .collect();
        }
        let out = out.reshape([seeds, self.ensemble, b, k]);
        (0..self.ensemble)
            .map(|e| out.clone().narrow(1, e, 1).reshape([seeds * b, k]))
            .collect()
    }
}

/// One learnable vector per task, projected onto the unit ball when read (TD-MPC2's
/// `ℓ₂ ≤ 1` constraint), concatenated to every network input.
#[derive(Module, Debug)]
pub struct TaskEmbedding {
    table: Param<Tensor<2>>,
}

impl TaskEmbedding {
    /// `N(0, 1/dim)` rows, so initial norms are near 1.
    pub fn new(tasks: usize, dim: usize, rng: &mut impl Rng, device: &Device) -> Self {
        let values = (0..tasks * dim)
            .map(|_| (crate::noise::standard_normal(rng) / (dim as f64).sqrt()) as f32)
            .collect();
        Self {
            table: Param::from_data(TensorData::new(values, [tasks, dim]), device),
        }
    }

    /// The seeds' tables (each `[tasks, dim]`) as one `[seeds·tasks, dim]` table, looked up
    /// at `seed·tasks + task`.
    pub fn stack(embeddings: Vec<Self>) -> Self {
        let parts = embeddings.into_iter().map(|e| e.table.val()).collect();
        Self {
            table: Param::from_tensor(Tensor::cat(parts, 0).detach()),
        }
    }

    /// Embeddings `[B, dim]` of the rows' tasks, each scaled to norm ≤ 1.
    pub fn lookup(&self, tasks: Tensor<1, Int>) -> Tensor<2> {
        Self::scaled(self.table.val().select(0, tasks))
    }

    /// [`TaskEmbedding::lookup`] outside the autodiff graph, for inputs whose gradient no
    /// step takes (the same values). A tracked lookup whose result is detached would leave
    /// an autodiff node holding the task indices until the graph is cleaned, and a second
    /// holder makes the next update's indices a new buffer instead of an in-place write:
    /// one a recorded update graph would no longer read.
    pub fn lookup_fixed(&self, tasks: Tensor<1, Int>) -> Tensor<2> {
        Self::scaled(self.table.val().inner().select(0, tasks))
    }

    /// Each row scaled to norm ≤ 1 (TD-MPC2's constraint).
    fn scaled(e: Tensor<2>) -> Tensor<2> {
        let norm = e.clone().square().sum_dim(1).sqrt().clamp_min(1.0);
        e / norm
    }
}

#[cfg(test)]
mod tests {
    use super::TaskEmbedding;
    use burn::tensor::{Int, Tensor, TensorData};
    use rand::SeedableRng;

    /// The untracked lookup gives the tracked one's values bit for bit (norms above and
    /// below 1 among the rows), and adds nothing to the table's gradient.
    #[test]
    fn the_fixed_lookup_is_the_lookup_without_its_gradient() {
        // The agent's parameters live on the autodiff device.
        let device = crate::backend::Device::flex().autodiff();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let e = TaskEmbedding::new(5, 4, &mut rng, &device);
        let tasks =
            Tensor::<1, Int>::from_data(TensorData::new(vec![3i64, 0, 3, 4, 1, 1], [6]), &device);
        let read = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        let fixed = e.lookup_fixed(tasks.clone());
        assert_eq!(read(e.lookup(tasks.clone()).inner()), read(fixed.clone()));
        let grad = |loss: Tensor<1>| {
            let grads = loss.backward();
            read(e.table.val().grad(&grads).expect("the table is tracked"))
        };
        let alone = grad(e.lookup(tasks.clone()).square().sum());
        let with_fixed = grad(e.lookup(tasks).square().sum() + fixed.square().sum());
        assert_eq!(alone, with_fixed);
    }
}
