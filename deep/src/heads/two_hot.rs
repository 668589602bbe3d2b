//! Two-hot: logits over HL-Gauss's range as C51 atoms, trained by cross-entropy to the
//! two-hot encoding of the scalar TD target, the lossless-binning control of Section 5.4.

use super::readout::{expectation, value_to_success};
use super::{Ctx, Next, Segments, Target, td};
use crate::losses::cross_entropy_logits;
use crate::targets::two_hot;
use burn::tensor::Tensor;
use successrl_tabular::targets::CategoricalSupport;

/// `V̂(s, a) = Σ_i softmax(z)_i z_i`, the atoms' expectation.
pub(super) fn value(out: Tensor<2>, support: CategoricalSupport) -> Tensor<1> {
    expectation(out, (0..support.atoms).map(|k| support.atom(k)))
}

/// `P̂(s⁺|s, a)` of the value (Theorem 4.4).
pub(super) fn success(out: Tensor<2>, support: CategoricalSupport, ctx: Ctx) -> Tensor<1> {
    value_to_success(value(out, support), ctx)
}

/// `V̄(s')`: two-hot bootstraps from the expected value, as HL-Gauss: it encodes a scalar
/// TD target (the lossless-binning control of Section 5.4).
pub(super) fn next(out: Tensor<2>, support: CategoricalSupport) -> Next {
    Next::Scalar(value(out, support))
}

/// The two-hot encoding of the `n`-step TD target on the atoms.
pub(super) fn target(
    seg: &Segments,
    next_value: Tensor<1>,
    gamma: f64,
    support: CategoricalSupport,
) -> Target {
    Target::Probs(two_hot(td::n_step(seg, next_value, gamma), support))
}

/// The cross-entropy of the logits against the two-hot encoding, per row.
pub(super) fn loss(out: Tensor<2>, t: &Tensor<2>) -> Tensor<1> {
    cross_entropy_logits(out, t.clone().detach())
}
