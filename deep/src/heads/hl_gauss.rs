//! HL-Gauss (Imani & White 2018; Farebrother et al. 2024): logits over `K` bins trained
//! by cross-entropy to the Gaussian histogram of the scalar TD target (Section 5.1).

use super::readout::{expectation, value_to_success};
use super::{Ctx, Next, Segments, Target, td};
use crate::losses::cross_entropy_logits;
use crate::targets::hl_gauss_project;
use burn::tensor::Tensor;
use successrl_tabular::targets::BinSupport;

/// `V̂(s, a) = Σ_k softmax(z)_k c_k`, the bin centres' expectation.
pub(super) fn value(out: Tensor<2>, support: BinSupport) -> Tensor<1> {
    expectation(out, (0..support.bins).map(|k| support.centre(k)))
}

/// `P̂(s⁺|s, a)` of the value (Theorem 4.4).
pub(super) fn success(out: Tensor<2>, support: BinSupport, ctx: Ctx) -> Tensor<1> {
    value_to_success(value(out, support), ctx)
}

/// `V̄(s')`: HL-Gauss bootstraps from the expected value.
pub(super) fn next(out: Tensor<2>, support: BinSupport) -> Next {
    Next::Scalar(value(out, support))
}

/// The HL-Gauss projection of the `n`-step TD target onto the bins.
pub(super) fn target(
    seg: &Segments,
    next_value: Tensor<1>,
    gamma: f64,
    support: BinSupport,
    sigma: f64,
) -> Target {
    Target::Probs(hl_gauss_project(
        td::n_step(seg, next_value, gamma),
        support,
        sigma,
    ))
}

/// The cross-entropy of the logits against the bin probabilities, per row.
pub(super) fn loss(out: Tensor<2>, t: &Tensor<2>) -> Tensor<1> {
    cross_entropy_logits(out, t.clone().detach())
}
