//! β-KL (Section 4.6, Appendix A.4): two softplus channels `(α, β)` per member, trained
//! by the forward KL to the moment-matched Beta target; the actor ascends the Beta mean.

use super::readout::{beta_params, success_to_value};
use super::{Ctx, Next, Segments, Target};
use crate::losses::beta_kl;
use crate::targets::beta_target;
use burn::tensor::Tensor;
use successrl_tabular::learners::rule::BETA_PARAM_MIN;
use successrl_tabular::reward_range::RewardRange;

/// `P̂(s⁺|s, a)`: the Beta mean `α/(α + β)` (Section 4.5), what the actor ascends.
pub(super) fn success(out: Tensor<2>) -> Tensor<1> {
    let (a, b) = beta_params(out);
    a.clone() / (a + b)
}

/// `V̂(s, a)` of the Beta mean (Theorem 4.4 inverted).
pub(super) fn value(out: Tensor<2>, ctx: Ctx) -> Tensor<1> {
    success_to_value(success(out), ctx)
}

/// The Beta moments `(μ', v' + μ'²)` at `s'`: a mixture's mean and second moment average
/// over the members (Appendix A.4: the moments aggregated by their mean).
pub(super) fn next(out: Tensor<2>) -> Next {
    let (a, b) = beta_params(out);
    let total = a.clone() + b.clone();
    let mean = a.clone() / total.clone();
    let var = a * b / (total.clone().square() * total.add_scalar(1.0));
    Next::Moments {
        second: var + mean.clone().square(),
        mean,
    }
}

/// The moment-matched Beta target `(α*, β*)` of Section 4.6 from the aggregated moments,
/// with where `ν*` sat at `nu_floor`.
pub(super) fn target(
    seg: &Segments,
    mean: Tensor<1>,
    second: Tensor<1>,
    gamma: f64,
    range: RewardRange,
    nu_floor: f64,
) -> Target {
    // Appendix A.4: β-KL targets are 1-step (checked when the agent is built).
    let reward = seg.rewards.clone().narrow(1, 0, 1).squeeze_dim::<1>(1);
    let var = (second - mean.clone().square()).clamp_min(0.0);
    let t = beta_target(
        reward,
        seg.terminal.clone(),
        mean,
        var,
        gamma,
        range,
        nu_floor,
    );
    Target::Beta {
        at_floor: t.nu.lower_equal_elem(nu_floor).float(),
        alpha: t.alpha,
        beta: t.beta,
    }
}

/// `KL(Beta(α*, β*) ‖ Beta(α, β))` per row.
pub(super) fn loss(out: Tensor<2>, alpha: &Tensor<1>, beta: &Tensor<1>) -> Tensor<1> {
    let (a, b) = beta_params(out);
    // As the scalar rule: a target with m* ∈ {0, 1} has α* or β* = 0 where the KL is
    // undefined; clamp it like the online parameters.
    beta_kl(
        alpha.clone().clamp_min(BETA_PARAM_MIN),
        beta.clone().clamp_min(BETA_PARAM_MIN),
        a,
        b,
    )
}
