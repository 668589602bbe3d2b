//! The fused LayerNorm as one differentiable backend operation: [`FusedLayerNorm`] (burn's
//! `Dispatch` routes a flex tensor to the flex kernels, a CubeCL one to the CubeCL kernels,
//! and a tracked one to the [`Autodiff`] implementation below, whose backward pass is one
//! call of the backend's [`NormKernels::norm_backward`] and the two column sums for `∂L/∂γ`
//! and `∂L/∂β`). Each backend's kernels are in their own module (`flex.rs`, `cube.rs`).

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, backend_extension};
use burn_backend::TensorMetadata;

/// The forward and input-gradient kernels, on the concrete backend; [`FusedLayerNorm`] is
/// their differentiable entry point.
pub trait NormKernels: Backend {
    /// The per-row statistics the forward pass leaves for the backward one (`[E, B, 1]`
    /// tensors; which ones is the backend's choice).
    type Stats: Clone + Send + core::fmt::Debug + 'static;

    /// `t` laid out as the kernels read it (a tensor stored in a matrix product's tiles is
    /// rewritten, a strided one made contiguous); any other returned as it is.
    fn rows(t: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `(y, statistics)` for `x` `[E, B, W]`, `γ`, `β` `[E, 1, W]`; `y` is `ReLU(LN(x))` if
    /// `relu`.
    fn norm_forward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
        relu: bool,
    ) -> (FloatTensor<Self>, Self::Stats);

    /// `(∂L/∂x, ∂L/∂y·x̂, ∂L/∂(γx̂ + β))` from the forward pass's `x`, `γ`, statistics and
    /// `∂L/∂y`, with the forward output `y` when it was `ReLU(LN(x))` (the third is then
    /// `∂L/∂y` masked by the ReLU; without `y` it is `∂L/∂y` itself).
    fn norm_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        stats: Self::Stats,
        dy: FloatTensor<Self>,
        relu_output: Option<FloatTensor<Self>>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// The fused LayerNorm as a backend operation (see the module's documentation).
#[backend_extension(Cube: cfg(all(feature = "cuda", not(feature = "fusion"))), Flex, Autodiff)]
pub trait FusedLayerNorm: Backend {
    /// `(x − μ)/√(σ² + ε)·γ + β` over the last axis of `x` `[E, B, W]`, `γ`, `β` `[E, 1, W]`,
    /// then its ReLU if `relu` (one pass for both).
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
        relu: bool,
    ) -> FloatTensor<Self>;
}

/// What the backward pass keeps: `x`, `γ`, the row statistics (the forward pass's, so
/// nothing is recomputed but `x̂`), and the output `y` when it went through the ReLU (its
/// mask).
type Saved<B> = (
    FloatTensor<B>,
    FloatTensor<B>,
    <B as NormKernels>::Stats,
    Option<FloatTensor<B>>,
);

#[derive(Debug)]
struct FusedLayerNormBackward;

impl<B: NormKernels> Backward<B, 3> for FusedLayerNormBackward {
    type State = Saved<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_node, gamma_node, beta_node] = ops.parents;
        let dy = grads.consume::<B>(&ops.node);
        let (x, gamma, stats, relu_output) = ops.state;
        let rows = x.shape().dims::<3>()[1];
        let (dx, dy_xhat, d_beta) = B::norm_backward(x, gamma, stats, dy, relu_output);
        // The column sums over the batch are burn's, as its broadcast gradients are (which
        // sum only where the batch axis is broadcast: with one row the gradient is as is).
        let column_sum = |t| match rows {
            1 => t,
            _ => B::float_sum_dim(t, 1),
        };
        if let Some(node) = gamma_node {
            grads.register::<B>(node.id, column_sum(dy_xhat));
        }
        if let Some(node) = beta_node {
            grads.register::<B>(node.id, column_sum(d_beta));
        }
        if let Some(node) = x_node {
            grads.register::<B>(node.id, dx);
        }
    }
}

impl<B: NormKernels, C: CheckpointStrategy> FusedLayerNorm for Autodiff<B, C> {
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
        relu: bool,
    ) -> FloatTensor<Self> {
        // Compute-bound in checkpointing's sense: the state is kept, never recomputed.
        match FusedLayerNormBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                // Laid out once, for the forward kernel and the saved state both.
                let (xp, gp) = (B::rows(x.into_primitive()), B::rows(gamma.into_primitive()));
                let (y, stats) =
                    B::norm_forward(xp.clone(), gp.clone(), beta.into_primitive(), epsilon, relu);
                let relu_output = relu.then(|| y.clone());
                prep.finish((xp, gp, stats, relu_output), y)
            }
            OpsKind::UnTracked(prep) => {
                let (y, _) = B::norm_forward(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    epsilon,
                    relu,
                );
                prep.finish(y)
            }
        }
    }
}
