//! LayerNorm over the last axis with per-member gain and offset, the one formula of the
//! networks of Appendix A.2–A.3 ([`crate::nets::LayerNorm`]), in two implementations of
//! the same arithmetic:
//!
//! - [`composed`]: burn's tensor operations, on every backend (about ten tensor passes
//!   forward and twenty-five backward per LayerNorm, each with its autodiff node);
//! - fused (the default where it runs): the LayerNorm and the ReLU after it
//!   ([`forward_relu`]) as one backend operation with its own backward pass
//!   (`autodiff.rs`), on two backends:
//!   - flex, the CPU backend (`flex.rs`): two element-wise passes forward and three
//!     backward (four with the ReLU), the composed form's arithmetic **bit for bit** (its
//!     sums are flex's own); it makes the pendulum preset's update 1.3–1.5× faster
//!     (BENCHMARKS.md, "Lever 4");
//!   - CUDA, in `cuda` builds without burn's `fusion` (`cube.rs`): one CubeCL kernel
//!     forward and one backward; it sums in another order, so it agrees with [`composed`]
//!     to rounding, not bit for bit; it makes the GPU's update 1.3–1.7× faster
//!     (BENCHMARKS.md, "Lever 3 measured"); `successrl bench layer-norm` checks and times
//!     the two against each other.
//!
//! [`select`] picks the implementation for the process; the CLI reads it from the
//! environment variable `SUCCESSRL_LAYER_NORM` (`composed` or `fused`).

mod autodiff;
#[cfg(all(feature = "cuda", not(feature = "fusion")))]
mod cube;
mod flex;
#[cfg(feature = "probes")]
pub mod probe;

use burn::tensor::Tensor;

pub use crate::implementation::Implementation;
#[cfg(all(feature = "cuda", not(feature = "fusion")))]
pub(crate) use autodiff::two_stage_column_sum;

/// Whether this build has the CUDA fused kernels: `cuda` without burn's operation fusion
/// (which wraps the CubeCL backend in another type, for which they are not implemented).
/// The flex kernels are in every build.
pub const CUBE_FUSED_BUILT: bool = cfg!(all(feature = "cuda", not(feature = "fusion")));

/// The environment variable the CLI reads the [`Implementation`] from: `composed` (burn's
/// tensor operations, [`composed`]) or `fused` (the fused operation on flex and, where
/// [`CUBE_FUSED_BUILT`], CUDA devices; [`composed`] on the others).
pub const ENV: &str = "SUCCESSRL_LAYER_NORM";

/// The implementation [`forward`] runs on `device` for f32 tensors: the selected one, or
/// the composed form where the fused kernels do not run (devices other than flex and, in
/// builds with [`CUBE_FUSED_BUILT`], CUDA).
pub fn in_effect(device: &crate::backend::Device) -> Implementation {
    match selected() == Implementation::Fused && fused_runs_on(device) {
        true => Implementation::Fused,
        false => Implementation::Composed,
    }
}

/// Whether `device` (or the device under its autodiff) is one the fused kernels run on.
pub(crate) fn fused_runs_on(device: &crate::backend::Device) -> bool {
    use crate::backend::{is_cube, is_flex};
    is_flex(device) || (CUBE_FUSED_BUILT && is_cube(device))
}

/// The process's choice, set by [`select`] or by [`ENV`] (the CLI reads it at start).
pub static CHOICE: crate::implementation::Choice = crate::implementation::Choice::fused(ENV);

/// Sets the implementation [`forward`] uses from now on, in the whole process.
pub fn select(implementation: Implementation) {
    CHOICE.select(implementation)
}

/// The implementation [`select`] last set (before: fused).
pub fn selected() -> Implementation {
    CHOICE.selected()
}

/// `(x − mean) / √(var + ε) · γ + β` over the last axis of `x` `[E, B, W]`, with `γ`, `β`
/// `[E, 1, W]`, by the implementation [`select`] set.
pub fn forward(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, epsilon: f64) -> Tensor<3> {
    normalise(x, gamma, beta, epsilon, false)
}

/// `ReLU(LayerNorm(x))`, the networks' `LN → ReLU` ([`forward`], then burn's `relu`), by
/// the implementation [`select`] set: the fused kernels apply the ReLU in the same pass.
pub fn forward_relu(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, epsilon: f64) -> Tensor<3> {
    normalise(x, gamma, beta, epsilon, true)
}

/// [`forward`], then the ReLU if `relu`: the fused kernels where they are in effect on
/// `x`'s device and take these tensors, else the composed form.
fn normalise(
    x: Tensor<3>,
    gamma: Tensor<3>,
    beta: Tensor<3>,
    epsilon: f64,
    relu: bool,
) -> Tensor<3> {
    if in_effect(&x.device()) == Implementation::Fused && fused_applies(&x, &gamma, &beta) {
        return fused_kernels(x, gamma, beta, epsilon, relu);
    }
    match relu {
        false => composed(x, gamma, beta, epsilon),
        true => composed_relu(x, gamma, beta, epsilon),
    }
}

/// The composed LayerNorm: biased variance, the operations, in order, of burn 0.22's
/// default `layer_norm`, which is what its autodiff and burn-cuda run.
pub fn composed(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, epsilon: f64) -> Tensor<3> {
    let mean = x.clone().mean_dim(2);
    let centred = x - mean;
    let var = centred.clone().square().mean_dim(2);
    let normalised = centred / var.add_scalar(epsilon).sqrt();
    normalised * gamma + beta
}

/// burn's `relu` of [`composed`].
pub fn composed_relu(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, epsilon: f64) -> Tensor<3> {
    burn::tensor::activation::relu(composed(x, gamma, beta, epsilon))
}

/// Whether the fused kernels can take `x` with `γ` and `β` (on a device they run on,
/// tracked by autodiff or not): non-empty f32 tensors, `γ` and `β` `[E, 1, W]` for `x`
/// `[E, B, W]` (the kernels broadcast nothing, where the composed form would).
pub fn fused_applies(x: &Tensor<3>, gamma: &Tensor<3>, beta: &Tensor<3>) -> bool {
    let [e, b, w] = x.dims();
    let f32 = |t: &Tensor<3>| t.dtype() == burn::tensor::DType::F32;
    e * b * w > 0
        && gamma.dims() == [e, 1, w]
        && beta.dims() == [e, 1, w]
        && f32(x)
        && f32(gamma)
        && f32(beta)
}

/// The fused LayerNorm (see the module's documentation); `x`, `γ` and `β` must be on a
/// device it runs on (flex, or CubeCL in builds with [`CUBE_FUSED_BUILT`]) and satisfy
/// [`fused_applies`].
pub fn fused(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, epsilon: f64) -> Tensor<3> {
    fused_kernels(x, gamma, beta, epsilon, false)
}

/// [`fused`] with the ReLU in the same kernels: [`composed_relu`]'s arithmetic.
pub fn fused_relu(x: Tensor<3>, gamma: Tensor<3>, beta: Tensor<3>, epsilon: f64) -> Tensor<3> {
    fused_kernels(x, gamma, beta, epsilon, true)
}

fn fused_kernels(
    x: Tensor<3>,
    gamma: Tensor<3>,
    beta: Tensor<3>,
    epsilon: f64,
    relu: bool,
) -> Tensor<3> {
    use autodiff::FusedLayerNorm;
    use burn::backend::Dispatch;
    let y = <Dispatch as FusedLayerNorm>::fused_layer_norm(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        epsilon as f32,
        relu,
    );
    Tensor::from_dispatch(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nothing in the tests calls [`select`], so this is the build's default: fused, in
    /// effect on flex (and on CUDA devices where its kernels are built).
    #[test]
    fn fused_is_the_default() {
        assert_eq!(selected(), Implementation::Fused);
        let cpu = crate::backend::Device::flex();
        assert_eq!(in_effect(&cpu), Implementation::Fused);
        assert!(crate::backend::is_flex(&cpu) && !crate::backend::is_cube(&cpu));
    }
}
