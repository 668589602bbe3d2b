//! Ps⁺: a sigmoid success critic trained with binary cross-entropy (Section 4.2) on the
//! target of Eq. (6) under the asymmetric bounds of Section 4.3; Ps⁺ (log) is the same
//! critic with the actor ascending `log σ(z)`, the Bayesian update of Section 4.4.

use super::readout::{column, success_to_value};
use super::{Ctx, Next, Segments, Target};
use crate::losses::bce_with_logit;
use crate::targets::psplus_n_step;
use burn::tensor::Tensor;
use burn::tensor::activation::{log_sigmoid, sigmoid};
use successrl_tabular::reward_range::RewardRange;

/// `P̂(s⁺|s, a) = σ(z)`, what the Ps⁺ actor ascends.
pub(super) fn success(out: Tensor<2>) -> Tensor<1> {
    sigmoid(column(out))
}

/// `log σ(z)`, what the Ps⁺ (log) actor ascends (Eq. (7), Section 4.4).
pub(super) fn log_success(out: Tensor<2>) -> Tensor<1> {
    log_sigmoid(column(out))
}

/// `V̂(s, a)` of the success probability (Theorem 4.4 inverted).
pub(super) fn value(out: Tensor<2>, ctx: Ctx) -> Tensor<1> {
    success_to_value(success(out), ctx)
}

/// `P̄(s⁺|s')`.
pub(super) fn next(out: Tensor<2>) -> Next {
    Next::Scalar(success(out))
}

/// The `n`-step form of the target (6) (recursion (5) unrolled), with `P̄(s⁺|s_j) =
/// R₋/(R₋+R₊)` at a terminal `s_j` (Definition 4.3).
pub(super) fn target(
    seg: &Segments,
    next_success: Tensor<1>,
    gamma: f64,
    range: RewardRange,
) -> Target {
    Target::Scalar(psplus_n_step(
        seg.rewards.clone(),
        seg.mask.clone(),
        seg.terminal.clone(),
        next_success,
        gamma,
        range,
    ))
}

/// The binary cross-entropy of the logit against the soft target, per row.
pub(super) fn loss(out: Tensor<2>, y: &Tensor<1>) -> Tensor<1> {
    bce_with_logit(column(out), y.clone().detach())
}
