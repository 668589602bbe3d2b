//! TD: a scalar critic trained with MSE on the `n`-step TD target of Eq. (2).

use super::readout::{column, value_to_success};
use super::{Ctx, Next, Segments, Target};
use crate::losses::mse;
use crate::targets::td_n_step;
use burn::tensor::Tensor;

/// `V̂(s, a)`: the critic's one output.
pub(super) fn value(out: Tensor<2>) -> Tensor<1> {
    column(out)
}

/// `P̂(s⁺|s, a)` of the value (Theorem 4.4).
pub(super) fn success(out: Tensor<2>, ctx: Ctx) -> Tensor<1> {
    value_to_success(value(out), ctx)
}

/// `V̄(s')`.
pub(super) fn next(out: Tensor<2>) -> Next {
    Next::Scalar(value(out))
}

/// The `n`-step TD target `Σ_{k<j} γ^k r_k + γ^j (1 − d) V̄(s_j)` (Eq. (2) unrolled); the
/// binned rules that encode a scalar target (HL-Gauss, two-hot) start from it too.
pub(super) fn n_step(seg: &Segments, next_value: Tensor<1>, gamma: f64) -> Tensor<1> {
    td_n_step(
        seg.rewards.clone(),
        seg.mask.clone(),
        seg.terminal.clone(),
        next_value,
        gamma,
    )
}

/// The TD target (Eq. (2)).
pub(super) fn target(seg: &Segments, next_value: Tensor<1>, gamma: f64) -> Target {
    Target::Scalar(n_step(seg, next_value, gamma))
}

/// `½(V̂ − y)²` per row.
pub(super) fn loss(out: Tensor<2>, y: &Tensor<1>) -> Tensor<1> {
    mse(column(out), y.clone().detach())
}
