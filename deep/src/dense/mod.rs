//! The dense layers' affine map `y = x·W + b` per ensemble member (the networks of
//! Appendix A.2–A.3, [`crate::nets::Dense`]), in two implementations of the same
//! arithmetic:
//!
//! - [`composed`]: burn's `matmul` and broadcast `+`, on every backend (the CPU path,
//!   whose bits the golden tests pin);
//! - fused (the default where it runs): one backend operation with its own backward pass
//!   (`autodiff.rs`), whose products on CUDA are cuBLASLt's (`cublaslt.rs`, in `cuda`
//!   builds without burn's `fusion`) with the bias as the forward product's epilogue and
//!   the bias gradient the weight-gradient product's. The products sum in another order than
//!   burn-cuda's (TF32 both), so the update agrees with [`composed`] to rounding, not bit
//!   for bit (`bench update --capture` prints the distance after N updates); in bf16 the
//!   product is written in f32 where [`composed`] rounds it to bf16. On flex (`flex.rs`)
//!   the operation is burn's products again: the CPU twin its tests run on.
//!
//! [`select`] picks the implementation for the process; the CLI reads it from the
//! environment variable [`ENV`].

mod autodiff;
#[cfg(all(feature = "cuda", not(feature = "fusion")))]
mod cublaslt;
mod flex;
#[cfg(feature = "probes")]
pub mod probe;

use crate::implementation::{Choice, Implementation};
use burn::tensor::{FloatDType, Tensor};
use serde::{Deserialize, Serialize};

/// Number format of the dense layers' matrix products. Appendix A.2 trains with a bf16
/// forward pass: with `bf16`, inputs, weights and biases are rounded to bf16 for the
/// product (tensor cores) and the result is returned in f32; parameters, LayerNorm,
/// heads, losses and the optimiser stay f32 (mixed precision, as `torch.autocast`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    F32,
    Bf16,
}

/// Whether this build has the cuBLASLt products: `cuda` without burn's operation fusion
/// (which wraps the CubeCL backend in another type).
pub const CUBLASLT_BUILT: bool = cfg!(all(feature = "cuda", not(feature = "fusion")));

/// The environment variable the CLI reads the [`Implementation`] from: `composed` (burn's
/// products, [`composed`]) or `fused` (the cuBLASLt operation on CUDA devices where
/// [`CUBLASLT_BUILT`]; [`composed`] on the others).
pub const ENV: &str = "SUCCESSRL_DENSE";

/// The process's choice, set by [`select`] or by [`ENV`] (the CLI reads it at start).
pub static CHOICE: Choice = Choice::fused(ENV);

/// Sets the implementation [`forward`] uses from now on, in the whole process.
pub fn select(implementation: Implementation) {
    CHOICE.select(implementation)
}

/// The implementation [`select`] last set (before: fused).
pub fn selected() -> Implementation {
    CHOICE.selected()
}

/// The implementation [`forward`] runs on `device`: the selected one where the fused
/// operation's products are built for the device (CUDA), [`composed`] elsewhere.
pub fn in_effect(device: &burn::tensor::Device) -> Implementation {
    match selected() == Implementation::Fused
        && CUBLASLT_BUILT
        && crate::device_kind::is_cube(device)
    {
        true => Implementation::Fused,
        false => Implementation::Composed,
    }
}

/// `x·W + b` of `x` `[E, B, in]`, `W` `[E, in, out]`, `b` `[E, 1, out]`, by the
/// implementation in effect on `x`'s device, its products in `precision`.
pub fn forward(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>, precision: Precision) -> Tensor<3> {
    if in_effect(&x.device()) == Implementation::Fused && fused_applies(&x, &w, &b) {
        return fused(x, w, b, precision);
    }
    composed(x, w, b, precision)
}

/// burn's product and broadcast sum; with bf16, inputs, weights and biases rounded to
/// bf16 for the product (tensor cores) and the result returned in f32 (mixed precision,
/// as `torch.autocast`).
pub fn composed(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>, precision: Precision) -> Tensor<3> {
    match precision {
        Precision::F32 => x.matmul(w) + b,
        Precision::Bf16 => {
            let bf = FloatDType::BF16;
            (x.cast(bf).matmul(w.cast(bf)) + b.cast(bf)).cast(FloatDType::F32)
        }
    }
}

/// Whether the fused operation takes these tensors: non-empty f32 `x` `[E, B, in]`, `W`
/// `[E, in, out]`, `b` `[E, 1, out]` (it broadcasts nothing the layer does not).
pub fn fused_applies(x: &Tensor<3>, w: &Tensor<3>, b: &Tensor<3>) -> bool {
    let ([e, rows, inputs], [we, wi, out]) = (x.dims(), w.dims());
    let f32 = |t: &Tensor<3>| t.dtype() == burn::tensor::DType::F32;
    e * rows * inputs * out > 0
        && [we, wi] == [e, inputs]
        && b.dims() == [e, 1, out]
        && f32(x)
        && f32(w)
        && f32(b)
}

/// The fused operation (see the module's documentation) on a device it runs on (flex, or
/// CUDA where [`CUBLASLT_BUILT`]), for tensors [`fused_applies`] takes.
pub fn fused(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>, precision: Precision) -> Tensor<3> {
    use autodiff::FusedDense;
    use burn::backend::Dispatch;
    let y = <Dispatch as FusedDense>::fused_dense(
        x.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
        precision == Precision::Bf16,
    );
    Tensor::from_dispatch(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use burn::tensor::TensorData;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data()
            .convert::<f32>()
            .try_into_vec()
            .expect("f32 values")
    }

    fn random(shape: [usize; 3], rng: &mut ChaCha8Rng, device: &Device) -> Tensor<3> {
        let n = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::from_data(TensorData::new(v, shape), device)
    }

    /// The CPU runs the composed layer whatever is selected (the golden tests' bits).
    #[test]
    fn the_cpu_runs_the_composed_layer() {
        assert_eq!(in_effect(&Device::flex()), Implementation::Composed);
    }

    /// The fused operation on flex against the composed layer: the output and the
    /// gradients of `x`, `W` and `b` through a loss that weights every output, for
    /// members with their own rows and with rows broadcast to every member (the critics'
    /// input), f32 and bf16. f32 runs the same products and sums, so it is equal bit for
    /// bit; bf16 writes its bias gradient in f32 where the composed one sums in bf16.
    #[test]
    fn the_operation_matches_the_composed_layer() {
        let device = Device::flex().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (precision, broadcast) in [
            (Precision::F32, false),
            (Precision::F32, true),
            (Precision::Bf16, false),
        ] {
            let (e, b, i, o) = (3, 5, 4, 6);
            let x0 = match broadcast {
                false => random([e, b, i], &mut rng, &device),
                true => random([1, b, i], &mut rng, &device),
            };
            let (w0, b0) = (
                random([e, i, o], &mut rng, &device),
                random([e, 1, o], &mut rng, &device),
            );
            let weights = random([e, b, o], &mut rng, &device);
            let run = |fused_op: bool| {
                let (x, w, bias) = (
                    x0.clone().require_grad(),
                    w0.clone().require_grad(),
                    b0.clone().require_grad(),
                );
                let xe = x.clone().expand([e, b, i]);
                let y = match fused_op {
                    true => fused(xe, w.clone(), bias.clone(), precision),
                    false => composed(xe, w.clone(), bias.clone(), precision),
                };
                let grads = (y.clone() * weights.clone()).sum().backward();
                let g = |t: &Tensor<3>| values(t.grad(&grads).expect("a gradient"));
                (values(y), g(&x), g(&w), g(&bias))
            };
            let (f, c) = (run(true), run(false));
            let tol = match precision {
                Precision::F32 => 0.0,
                Precision::Bf16 => 0.05,
            };
            let parts = [(&f.0, &c.0), (&f.1, &c.1), (&f.2, &c.2), (&f.3, &c.3)];
            for (k, (got, want)) in parts.into_iter().enumerate() {
                assert_eq!(got.len(), want.len());
                for (g, w) in got.iter().zip(want) {
                    assert!(
                        (g - w).abs() <= tol * w.abs().max(1.0),
                        "{precision:?} broadcast {broadcast}, part {k}: {g} vs {w}"
                    );
                }
            }
        }
    }
}
