//! Readouts shared by the heads: a critic member's raw outputs `[B, K]` read as a scalar
//! column, an expectation over bins or atoms, Beta parameters, or mapped between value
//! and success probability (Theorem 4.4).

use super::Ctx;
use burn::tensor::Tensor;
use burn::tensor::activation::{softmax, softplus};
use successrl_tabular::learners::rule::BETA_PARAM_MIN;

/// `(α, β) = max(softplus(x), 1e-3)` per channel (Appendix A.4).
pub fn beta_params(out: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
    let p = softplus(out, 1.0).clamp_min(BETA_PARAM_MIN);
    (
        p.clone().narrow(1, 0, 1).squeeze_dim::<1>(1),
        p.narrow(1, 1, 1).squeeze_dim::<1>(1),
    )
}

/// The first output of each row (the scalar critics' one output).
pub(super) fn column(out: Tensor<2>) -> Tensor<1> {
    out.narrow(1, 0, 1).squeeze_dim::<1>(1)
}

/// `P̂(s⁺|s, a)` of a value `V̂(s, a)` (Theorem 4.4).
pub(super) fn value_to_success(value: Tensor<1>, ctx: Ctx) -> Tensor<1> {
    affine(value, |v| ctx.range.value_to_success(v, ctx.gamma))
}

/// `V̂(s, a)` of a success probability `P̂(s⁺|s, a)` (Theorem 4.4 inverted).
pub(super) fn success_to_value(success: Tensor<1>, ctx: Ctx) -> Tensor<1> {
    affine(success, |p| ctx.range.success_to_value(p, ctx.gamma))
}

/// Applies the affine scalar map `f` (one of the Theorem 4.4 maps) elementwise, so the
/// tensor form cannot drift from the scalar definition.
fn affine(x: Tensor<1>, f: impl Fn(f64) -> f64) -> Tensor<1> {
    let (at0, at1) = (f(0.0), f(1.0));
    x.mul_scalar(at1 - at0).add_scalar(at0)
}

/// `Σ_k softmax(z)_k c_k` per row.
pub(super) fn expectation(logits: Tensor<2>, centres: impl Iterator<Item = f64>) -> Tensor<1> {
    let c = crate::constants::row(centres, &logits.device());
    let k = c.dims()[1];
    softmax(logits, 1)
        .matmul(c.reshape([k, 1]))
        .squeeze_dim::<1>(1)
}
