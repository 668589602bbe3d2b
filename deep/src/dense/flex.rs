//! The dense layer's operation on flex, the CPU backend: burn's own products, the
//! operation's forward and backward written out as burn's autodiff runs the composed layer
//! (`∂L/∂x = ∂L/∂y·Wᵀ`, `∂L/∂W = xᵀ·∂L/∂y`, `∂L/∂b = Σ_rows ∂L/∂y`). It is the CPU twin
//! of the cuBLASLt operation (`cublaslt.rs`): the tests check the operation's wiring here
//! against the composed layer, where a CPU runs them. The networks keep the composed layer
//! on the CPU ([`super::in_effect`]).

use super::autodiff::{DenseKernels, FusedDense};
use burn::backend::Flex;
use burn::backend::flex::FlexTensor;
use burn::tensor::FloatDType;
use burn_backend::TensorMetadata;
use burn_backend::ops::FloatTensorOps;

fn to(t: FlexTensor, dtype: FloatDType) -> FlexTensor {
    Flex::float_cast(t, dtype)
}

fn transposed(t: FlexTensor) -> FlexTensor {
    Flex::float_swap_dims(t, 1, 2)
}

impl DenseKernels for Flex {
    fn dense_forward(
        x: FlexTensor,
        w: FlexTensor,
        b: FlexTensor,
        bf16: bool,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        match bf16 {
            false => {
                let y = Flex::float_add(Flex::float_matmul(x.clone(), w.clone()), b);
                (y, x, w)
            }
            true => {
                let (xb, wb) = (to(x, FloatDType::BF16), to(w, FloatDType::BF16));
                let y = Flex::float_matmul(xb.clone(), wb.clone());
                let y = Flex::float_add(to(y, FloatDType::F32), b);
                (y, xb, wb)
            }
        }
    }

    fn dense_backward(
        x: FlexTensor,
        w: FlexTensor,
        dy: FlexTensor,
        bf16: bool,
        [want_dx, want_dw, want_db]: [bool; 3],
    ) -> [Option<FlexTensor>; 3] {
        let rows = dy.shape().dims::<3>()[1];
        // With one row the bias is not broadcast: its gradient is `∂L/∂y` itself.
        let db = want_db.then(|| match rows {
            1 => dy.clone(),
            _ => Flex::float_sum_dim(dy.clone(), 1),
        });
        let dy = match bf16 {
            true => to(dy, FloatDType::BF16),
            false => dy,
        };
        let f32 = |t: FlexTensor| match bf16 {
            true => to(t, FloatDType::F32),
            false => t,
        };
        let dx = want_dx.then(|| f32(Flex::float_matmul(dy.clone(), transposed(w))));
        let dw = want_dw.then(|| f32(Flex::float_matmul(transposed(x), dy)));
        [dx, dw, db]
    }
}

impl FusedDense for Flex {
    fn fused_dense(x: FlexTensor, w: FlexTensor, b: FlexTensor, bf16: bool) -> FlexTensor {
        Self::dense_forward(x, w, b, bf16).0
    }
}
