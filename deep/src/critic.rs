//! Critic ensembles (Appendix A.3: 2 members with mean aggregation on D4RL, 1 on ExORL
//! and MT80) and the learnable task embedding of the multitask protocol (96-d, ‖e‖₂ ≤ 1).

use crate::nets::{MlpShape, Precision, ResidualMlp};
use burn::module::{Module, Param};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;

/// `members` independent residual MLPs on `[s, a]`, each with the rule's raw outputs,
/// evaluated as one batched network (one product per layer for the whole ensemble).
#[derive(Module, Debug)]
pub struct Critic {
    net: ResidualMlp,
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
            net: ResidualMlp::new(members, inputs, outputs, shape, precision, rng, device),
        }
    }

    /// Raw outputs `[B, K]` of each member at `(x, a)`.
    pub fn forward(&self, x: Tensor<2>, action: Tensor<2>) -> Vec<Tensor<2>> {
        let out = self.net.forward_shared(Tensor::cat(vec![x, action], 1));
        let [members, b, k] = out.dims();
        (0..members)
            .map(|e| out.clone().narrow(0, e, 1).reshape([b, k]))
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

    /// Embeddings `[B, dim]` of the rows' tasks, each scaled to norm ≤ 1.
    pub fn lookup(&self, tasks: Tensor<1, Int>) -> Tensor<2> {
        let e = self.table.val().select(0, tasks);
        let norm = e.clone().square().sum_dim(1).sqrt().clamp_min(1.0);
        e / norm
    }
}
