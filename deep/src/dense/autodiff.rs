//! The dense layer as one differentiable backend operation: [`FusedDense`] (burn's
//! `Dispatch` routes a CubeCL tensor to the cuBLASLt products, a flex one to the flex twin,
//! and a tracked one to the [`Autodiff`] implementation below, whose backward pass is
//! [`DenseKernels::dense_backward`]: two products and the bias gradient).

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, backend_extension};

/// The products of one dense layer `y = x·W + b` (`x` `[E, B, in]`, `W` `[E, in, out]`, `b`
/// `[E, 1, out]`), on the concrete backend; [`FusedDense`] is their differentiable entry
/// point.
pub trait DenseKernels: Backend {
    /// `(y, x', W')`: `y` in f32, and the operands as the products read them (rounded to
    /// bf16 when `bf16`), which the backward pass takes instead of `x` and `W`.
    fn dense_forward(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        bf16: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// `(∂L/∂x = ∂L/∂y·W'ᵀ, ∂L/∂W = x'ᵀ·∂L/∂y, ∂L/∂b = Σ_rows ∂L/∂y)` in f32 (`∂L/∂b`
    /// `[E, 1, out]`; with one row, `∂L/∂y` itself), each only where asked for.
    fn dense_backward(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        dy: FloatTensor<Self>,
        bf16: bool,
        wanted: [bool; 3],
    ) -> [Option<FloatTensor<Self>>; 3];
}

/// The dense layer as a backend operation (see the module's documentation).
#[backend_extension(Cube: cfg(all(feature = "cuda", not(feature = "fusion"))), Flex, Autodiff)]
pub trait FusedDense: Backend {
    /// `x·W + b` per member, the product in bf16 with f32 accumulation if `bf16`; the
    /// result in f32.
    fn fused_dense(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        bf16: bool,
    ) -> FloatTensor<Self>;
}

#[derive(Debug)]
struct FusedDenseBackward;

impl<B: DenseKernels> Backward<B, 3> for FusedDenseBackward {
    /// `x'`, `W'` (the operands as the products read them) and the precision.
    type State = (FloatTensor<B>, FloatTensor<B>, bool);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_node, w_node, b_node] = ops.parents;
        let dy = grads.consume::<B>(&ops.node);
        let (x, w, bf16) = ops.state;
        let wanted = [x_node.is_some(), w_node.is_some(), b_node.is_some()];
        let [dx, dw, db] = B::dense_backward(x, w, dy, bf16, wanted);
        if let (Some(node), Some(db)) = (b_node, db) {
            grads.register::<B>(node.id, db);
        }
        if let (Some(node), Some(dx)) = (x_node, dx) {
            grads.register::<B>(node.id, dx);
        }
        if let (Some(node), Some(dw)) = (w_node, dw) {
            grads.register::<B>(node.id, dw);
        }
    }
}

impl<B: DenseKernels, C: CheckpointStrategy> FusedDense for Autodiff<B, C> {
    fn fused_dense(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        bf16: bool,
    ) -> FloatTensor<Self> {
        // Compute-bound in checkpointing's sense: the operands are kept, never recomputed.
        match FusedDenseBackward
            .prepare::<C>([x.node(), w.node(), b.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (y, xp, wp) = B::dense_forward(
                    x.into_primitive(),
                    w.into_primitive(),
                    b.into_primitive(),
                    bf16,
                );
                prep.finish((xp, wp, bf16), y)
            }
            OpsKind::UnTracked(prep) => {
                let (y, _, _) = B::dense_forward(
                    x.into_primitive(),
                    w.into_primitive(),
                    b.into_primitive(),
                    bf16,
                );
                prep.finish(y)
            }
        }
    }
}
