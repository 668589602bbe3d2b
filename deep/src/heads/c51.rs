//! C51 (Bellemare et al. 2017): logits over `K` fixed atoms trained by cross-entropy to
//! the categorical projection of the next state's return distribution (Section 5.1).

use super::readout::{expectation, value_to_success};
use super::{Ctx, Next, Segments, Target};
use crate::losses::cross_entropy_logits;
use crate::targets::c51_n_step;
use burn::tensor::Tensor;
use burn::tensor::activation::softmax;
use successrl_tabular::targets::CategoricalSupport;

/// `V̂(s, a) = Σ_i softmax(z)_i z_i`, the atoms' expectation.
pub(super) fn value(out: Tensor<2>, support: CategoricalSupport) -> Tensor<1> {
    expectation(out, (0..support.atoms).map(|k| support.atom(k)))
}

/// `P̂(s⁺|s, a)` of the value (Theorem 4.4).
pub(super) fn success(out: Tensor<2>, support: CategoricalSupport, ctx: Ctx) -> Tensor<1> {
    value_to_success(value(out, support), ctx)
}

/// The atom probabilities `softmax(z)` `[B, K]` at `s'`.
pub(super) fn next(out: Tensor<2>) -> Next {
    Next::Probs(softmax(out, 1))
}

/// The `n`-step categorical projection of the next-state distribution onto the atoms.
pub(super) fn target(
    seg: &Segments,
    next_probs: Tensor<2>,
    gamma: f64,
    support: CategoricalSupport,
) -> Target {
    Target::Probs(c51_n_step(
        seg.rewards.clone(),
        seg.mask.clone(),
        seg.terminal.clone(),
        next_probs,
        gamma,
        support,
    ))
}

/// The cross-entropy of the logits against the projected distribution, per row.
pub(super) fn loss(out: Tensor<2>, t: &Tensor<2>) -> Tensor<1> {
    cross_entropy_logits(out, t.clone().detach())
}
