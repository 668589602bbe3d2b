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

    /// `Σ_rows t` of `t` `[E, B, W]` as `[E, 1, W]` (the gain and offset gradients): burn's
    /// `sum_dim`, unless the backend has a faster order of its own.
    fn column_sum(t: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_sum_dim(t, 1)
    }

    /// [`NormKernels::column_sum`] of two tensors of one shape (the gain's and the offset's
    /// gradients together): one pass where the backend has one.
    fn column_sums(
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        (Self::column_sum(a), Self::column_sum(b))
    }
}

/// [`NormKernels::column_sum`] in two stages: partial sums of chunks of up to 64 rows, then
/// the sum of the partial sums. burn-cubecl without autotuning reduces an axis with one
/// thread per output, so one pass over a 4096-row batch would run `E·W` threads of 4096
/// serial additions (about 0.5 ms a sum at MT80's shapes on an H100, BENCHMARKS.md "Kernels
/// per update"); two stages run `E·W·B/64` threads of 64, then `E·W` of `B/64`. The order of
/// the additions differs from one pass (rounding only), and is fixed from run to run.
#[cfg_attr(not(all(feature = "cuda", not(feature = "fusion"))), allow(dead_code))]
pub fn two_stage_column_sum<B: Backend>(t: FloatTensor<B>) -> FloatTensor<B> {
    let [e, b, w] = t.shape().dims::<3>();
    let chunk = (1..=b.min(64))
        .rev()
        .find(|&c| b.is_multiple_of(c))
        .expect("1 divides");
    if chunk == 1 || chunk == b {
        return B::float_sum_dim(t, 1);
    }
    let t = B::float_reshape(t, [e, b / chunk, chunk, w].into());
    let partial = B::float_reshape(B::float_sum_dim(t, 2), [e, b / chunk, w].into());
    B::float_sum_dim(partial, 1)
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
        // The column sums over the batch: burn's on flex, as its broadcast gradients are
        // (the composed form's bits), both in one kernel on CubeCL (one of them alone in
        // two stages, [`two_stage_column_sum`]); only where the batch axis is broadcast
        // (with one row the gradient is as is).
        let column_sum = |t| match rows {
            1 => t,
            _ => B::column_sum(t),
        };
        match (gamma_node, beta_node) {
            (Some(g), Some(b)) if rows > 1 => {
                let (d_gamma, d_beta) = B::column_sums(dy_xhat, d_beta);
                grads.register::<B>(g.id, d_gamma);
                grads.register::<B>(b.id, d_beta);
            }
            (g, b) => {
                if let Some(node) = g {
                    grads.register::<B>(node.id, column_sum(dy_xhat));
                }
                if let Some(node) = b {
                    grads.register::<B>(node.id, column_sum(d_beta));
                }
            }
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

#[cfg(test)]
mod tests {
    use super::two_stage_column_sum;
    use burn::backend::Flex;
    use burn::backend::flex::FlexTensor;
    use burn::tensor::TensorData;
    use burn_backend::ops::FloatTensorOps;

    fn column_sums(values: &[f32], [e, b, w]: [usize; 3], two_stage: bool) -> Vec<f32> {
        let t = FlexTensor::from_data(TensorData::new(values.to_vec(), [e, b, w]));
        let s = match two_stage {
            true => two_stage_column_sum::<Flex>(t),
            false => Flex::float_sum_dim(t, 1),
        };
        assert_eq!(
            burn_backend::TensorMetadata::shape(&s).dims::<3>(),
            [e, 1, w]
        );
        s.into_data().try_into_vec().expect("f32 values")
    }

    /// The two-stage sum is `Σ_rows` of each member's column: exact on small integers
    /// (every order gives the same sum), within f32 rounding on values of mixed sign, at
    /// batch sizes with a 64-row chunk (256), a smaller divisor (96: 48), none (67: prime,
    /// one pass) and one chunk (64).
    #[test]
    fn two_stages_sum_the_columns() {
        for (e, b, w) in [(2, 256, 5), (1, 96, 3), (3, 67, 2), (1, 64, 4)] {
            let n = e * b * w;
            let ints: Vec<f32> = (0..n).map(|i| ((i * 7919) % 13) as f32 - 6.0).collect();
            assert_eq!(
                column_sums(&ints, [e, b, w], true),
                column_sums(&ints, [e, b, w], false),
                "{e}x{b}x{w}"
            );
            let mixed: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.37).sin() * 1e3).collect();
            let (two, one) = (
                column_sums(&mixed, [e, b, w], true),
                column_sums(&mixed, [e, b, w], false),
            );
            let exact: Vec<f64> = (0..e * w)
                .map(|k| {
                    let (m, c) = (k / w, k % w);
                    (0..b).map(|r| f64::from(mixed[(m * b + r) * w + c])).sum()
                })
                .collect();
            for ((t, o), x) in two.iter().zip(&one).zip(&exact) {
                let tol = 1e-6 * 1e3 * b as f64;
                assert!((f64::from(*t) - x).abs() < tol, "{e}x{b}x{w}: {t} vs {x}");
                assert!((f64::from(*o) - x).abs() < tol, "{e}x{b}x{w}: {o} vs {x}");
            }
        }
    }
}
