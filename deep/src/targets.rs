//! Batched tensor forms (f32) of the scalar target rules in [`successrl_tabular::targets`].
//!
//! Each function computes, for every row `b` of a batch, what the scalar rule of the same
//! name returns for that row; the tests check this to 1e-5.
//!
//! Conventions (those of the scalar rules):
//! - Per-transition inputs are `[B]` tensors. `terminal` holds 0/1 floats (a row is
//!   terminal when its flag is above ½) and says whether the state reached after the last
//!   reward is terminal. The next-state estimate of a terminal row is ignored: it is
//!   masked out, not multiplied by zero, so a non-finite value there does not leak.
//! - `n`-step segments are a reward tensor `[B, n]` with a prefix mask `[B, n]`:
//!   `mask[b, k] = 1` for the `j_b ≤ n` rewards of row `b`'s segment (`k < j_b`) and `0`
//!   after; rewards under a zero mask are ignored. A segment cut short by a terminal state
//!   has `j_b < n` and `terminal[b] = 1`; one cut by the end of the stored data has
//!   `j_b < n` and `terminal[b] = 0` (then `next_*` is the estimate at `s_{j_b}`).
//! - Scalars (`gamma`, bounds, supports) are the scalar rules' own `f64` types.

use crate::constants::row;
use burn::tensor::{Bool, Tensor};
use successrl_tabular::reward_range::RewardRange;
use successrl_tabular::targets::{BinSupport, CategoricalSupport};

/// One-step TD target of Eq. (2), `r + γ(1 − d) V̄(s')`, as [`successrl_tabular::targets::td_target`].
pub fn td_target(
    reward: Tensor<1>,
    terminal: Tensor<1>,
    next_value: Tensor<1>,
    gamma: f64,
) -> Tensor<1> {
    reward
        + next_value
            .mask_fill(is_terminal(terminal), 0.0)
            .mul_scalar(gamma)
}

/// `n`-step TD target `Σ_{k<j} γ^k r_k + γ^j (1 − d) V̄(s_j)` per row, as
/// [`successrl_tabular::targets::td_n_step`] (segment layout in the module docs).
pub fn td_n_step(
    rewards: Tensor<2>,
    mask: Tensor<2>,
    terminal: Tensor<1>,
    next_value: Tensor<1>,
    gamma: f64,
) -> Tensor<1> {
    let (total, discount) = discounted_segment(rewards, mask, gamma);
    total + discount * next_value.mask_fill(is_terminal(terminal), 0.0)
}

/// Eq. (6) under the asymmetric bounds of Definition 4.3:
/// `y = (1−γ)(R₋ + r)/(R₋ + R₊) + γ P̄(s⁺|s')`, with `P̄(s⁺|s') = R₋/(R₋+R₊)` at a terminal
/// `s'`; as [`successrl_tabular::targets::psplus_target`].
pub fn psplus_target(
    reward: Tensor<1>,
    terminal: Tensor<1>,
    next_success: Tensor<1>,
    gamma: f64,
    range: RewardRange,
) -> Tensor<1> {
    let tail = next_success.mask_fill(is_terminal(terminal), range.terminal_success());
    termination_success(reward, range).mul_scalar(1.0 - gamma) + tail.mul_scalar(gamma)
}

/// `n`-step Ps⁺ target `(1−γ) Σ_{k<j} γ^k p(r_k) + γ^j P̄(s⁺|s_j)` (recursion (5) unrolled
/// `j` times), `p(r) = (R₋ + r)/(R₋ + R₊)`, with `P̄(s⁺|s_j) = R₋/(R₋+R₊)` at a terminal
/// `s_j`; as [`successrl_tabular::targets::psplus_n_step`].
pub fn psplus_n_step(
    rewards: Tensor<2>,
    mask: Tensor<2>,
    terminal: Tensor<1>,
    next_success: Tensor<1>,
    gamma: f64,
    range: RewardRange,
) -> Tensor<1> {
    let (total, discount) = discounted_segment(termination_success(rewards, range), mask, gamma);
    let tail = next_success.mask_fill(is_terminal(terminal), range.terminal_success());
    total.mul_scalar(1.0 - gamma) + discount * tail
}

/// HL-Gauss bin probabilities `[B, K]` of the targets `y` `[B]` clamped to the support:
/// `p_k = [Φ((e_{k+1}−y)/σ) − Φ((e_k−y)/σ)] / [Φ((e_K−y)/σ) − Φ((e_0−y)/σ)]`, as
/// [`successrl_tabular::targets::hl_gauss_project`] (`sigma` in value units).
pub fn hl_gauss_project(y: Tensor<1>, support: BinSupport, sigma: f64) -> Tensor<2> {
    let k = support.bins;
    let device = y.device();
    let y = y.clamp(support.lo, support.hi).unsqueeze_dim::<2>(1);
    let edges = row((0..=k).map(|i| support.edge(i)), &device);
    // Φ(x) = (1 + erf(x/√2))/2; the ½ and the 1 cancel in the ratio.
    let erf = (edges - y)
        .div_scalar(sigma * std::f64::consts::SQRT_2)
        .erf();
    let mass = erf.clone().narrow(1, 1, k) - erf.clone().narrow(1, 0, k);
    let total = erf.clone().narrow(1, k, 1) - erf.narrow(1, 0, 1);
    mass / total
}

/// C51 projection `[B, K]` of `Tz_j = clip(r + γ(1−d) z_j, lo, hi)` with next-state atom
/// probabilities `p_j` `[B, K]`: `m_i = Σ_j clip(1 − |Tz_j − z_i|/Δz, 0, 1) p_j`, as
/// [`successrl_tabular::targets::c51_project`] with one reward per row.
pub fn c51_project(
    reward: Tensor<1>,
    terminal: Tensor<1>,
    next_probs: Tensor<2>,
    gamma: f64,
    support: CategoricalSupport,
) -> Tensor<2> {
    let ones = reward.ones_like().unsqueeze_dim::<2>(1);
    c51_n_step(
        reward.unsqueeze_dim::<2>(1),
        ones,
        terminal,
        next_probs,
        gamma,
        support,
    )
}

/// `n`-step C51 projection of `Tz_j = clip(Σ_{k<j} γ^k r_k + γ^j (1−d) z_j, lo, hi)`, as
/// [`successrl_tabular::targets::c51_project`] with the segment's rewards (layout in the
/// module docs). The branch-free form builds `[B, K, K]` weights: fine for a target batch
/// (256 × 204² floats ≈ 43 MB).
pub fn c51_n_step(
    rewards: Tensor<2>,
    mask: Tensor<2>,
    terminal: Tensor<1>,
    next_probs: Tensor<2>,
    gamma: f64,
    support: CategoricalSupport,
) -> Tensor<2> {
    let (lo, dz, k) = (support.lo, support.delta(), support.atoms);
    let device = rewards.device();
    let (total, discount) = discounted_segment(rewards, mask, gamma);
    let done = is_terminal(terminal);
    // A terminal row's atoms all land on Tz = R, whatever p is: mask p so that a
    // non-finite next-state estimate there cannot leak.
    let next_probs = next_probs.mask_fill(
        done.clone()
            .unsqueeze_dim::<2>(1)
            .expand([total.dims()[0], k]),
        1.0 / k as f64,
    );
    let discount = discount.mask_fill(done, 0.0).unsqueeze_dim::<2>(1);
    // In atom units, (Tz_j − lo)/Δz = (R − (1 − γ')lo)/Δz + γ'j with γ' = γ^j(1−d): the
    // same point, computed without the cancellation of lo + jΔz in f32. Clipping Tz to
    // [lo, hi] is clipping it to [0, K−1].
    let offset = (total.unsqueeze_dim::<2>(1).sub_scalar(lo) + discount.clone().mul_scalar(lo))
        .div_scalar(dz);
    let atoms = row((0..k).map(|i| i as f64), &device);
    let tz_atoms = (offset + discount * atoms.clone()).clamp(0.0, (k - 1) as f64);
    // m[b, i] = Σ_j p[b, j] w[b, j, i].
    let weights = projection_weights(tz_atoms, atoms, crate::backend::is_flex(&device));
    next_probs
        .unsqueeze_dim::<3>(1)
        .matmul(weights)
        .squeeze_dim::<2>(1)
}

/// Two-hot encodings `[B, K]` of the targets `y` `[B]`: `y` clamped to `[lo, hi]` and
/// split between its two neighbouring atoms, `m_i = clip(1 − |y − z_i|/Δz, 0, 1)`, so
/// that `Σ_i m_i z_i = clip(y, lo, hi)`; as [`successrl_tabular::targets::two_hot`] (the
/// C51 projection of a point mass, without C51's `[B, K, K]` weights).
pub fn two_hot(y: Tensor<1>, support: CategoricalSupport) -> Tensor<2> {
    let (dz, k) = (support.delta(), support.atoms);
    let device = y.device();
    // In atom units from the support's centre (half the magnitude from its end, so half
    // the f32 rounding): clamping y to [lo, hi] is clamping (y − c)/Δz to ±(K−1)/2.
    let half = (k - 1) as f64 / 2.0;
    let at = y
        .sub_scalar((support.lo + support.hi) / 2.0)
        .div_scalar(dz)
        .clamp(-half, half)
        .unsqueeze_dim::<2>(1);
    split_weights(at - row((0..k).map(|i| i as f64 - half), &device))
}

/// The moment-matched Beta targets of Section 4.6, one entry per row (fields as in
/// [`successrl_tabular::targets::BetaTarget`]).
#[derive(Clone, Debug)]
pub struct BetaTargets {
    /// `m* = p₊ + γ μ'`.
    pub mean: Tensor<1>,
    /// `v* = p₊(1 − m*)² + p₋(m*)² + γ((μ' − m*)² + v')`.
    pub var: Tensor<1>,
    /// `ν* = max(ν_floor, m*(1 − m*)/v* − 1)`.
    pub nu: Tensor<1>,
    /// `α* = m* ν*`.
    pub alpha: Tensor<1>,
    /// `β* = (1 − m*) ν*`.
    pub beta: Tensor<1>,
}

/// Beta target of Section 4.6 for next-state moments `(μ', v')` (`next_mean`, `next_var`),
/// as [`successrl_tabular::targets::beta_target`] with
/// [`BetaMoments`](successrl_tabular::targets::BetaMoments) `{ mean: μ', var: v' }`.
/// `p₊ = (1−γ)(R₋ + r)/(R₋ + R₊)`, `p₋ = (1−γ) − p₊`; at a terminal `s'`,
/// `μ' = R₋/(R₋+R₊)` and `v' = 0` (Definition 4.3).
pub fn beta_target(
    reward: Tensor<1>,
    terminal: Tensor<1>,
    next_mean: Tensor<1>,
    next_var: Tensor<1>,
    gamma: f64,
    range: RewardRange,
    nu_floor: f64,
) -> BetaTargets {
    let done = is_terminal(terminal);
    let mu_next = next_mean.mask_fill(done.clone(), range.terminal_success());
    let v_next = next_var.mask_fill(done, 0.0);
    let p_plus = termination_success(reward.clone(), range).mul_scalar(1.0 - gamma);
    // m*, 1 − m* and μ' − m* are each formed from the inputs without a cancelling
    // subtraction (the same numbers as in the scalar rule, which subtracts in f64), so
    // the f32 variance keeps its relative precision when m* is near 0 or 1:
    // p₋ = (1−γ)(R₊ − r)/(R₋ + R₊), 1 − m* = p₋ + γ(1 − μ'), μ' − m* = (1−γ)μ' − p₊.
    let p_minus = reward
        .neg()
        .add_scalar(range.hi)
        .div_scalar(range.hi - range.lo)
        .mul_scalar(1.0 - gamma);
    let mean = p_plus.clone() + mu_next.clone().mul_scalar(gamma);
    let rest = p_minus.clone() + mu_next.clone().neg().add_scalar(1.0).mul_scalar(gamma);
    let gap = mu_next.mul_scalar(1.0 - gamma) - p_plus.clone();
    let var = p_plus * rest.clone().square()
        + p_minus * mean.clone().square()
        + (gap.square() + v_next).mul_scalar(gamma);
    let ratio = mean.clone() * rest.clone() / var.clone() - 1.0;
    // 0/0 (a certain outcome, m* ∈ {0, 1} with v* = 0) takes the floor, as f64::max does.
    let nu = ratio
        .clone()
        .mask_fill(ratio.is_nan(), nu_floor)
        .clamp_min(nu_floor);
    BetaTargets {
        alpha: mean.clone() * nu.clone(),
        beta: rest * nu.clone(),
        mean,
        var,
        nu,
    }
}

/// C51's weights `w[b, j, i] = clip(1 − |Tz_j − z_i|/Δz, 0, 1)` `[B, K, K]` from `Tz` in
/// atom units `[B, K]` and the atoms `0, 1, …, K−1` `[1, K]`: [`split_weights`] of the
/// offsets. With `one_pass` (flex, untracked inputs: the target is never differentiated)
/// the same `f32` operations in one pass over the `B·K²` weights on the host, where the
/// tensor form is five passes each allocating `B·K²` floats (about a fifth of the pendulum
/// C51 update, BENCHMARKS.md); bit for bit the tensor form (tested), but for the sign bit
/// of a NaN (a NaN target gives NaN weights either way).
fn projection_weights(tz_atoms: Tensor<2>, atoms: Tensor<2>, one_pass: bool) -> Tensor<3> {
    let [rows, k] = tz_atoms.dims();
    let host = |t: &Tensor<2>| t.clone().into_data().try_into_vec::<f32>().ok();
    if one_pass
        && !tz_atoms.is_require_grad()
        && let (Some(tz), Some(at)) = (host(&tz_atoms), host(&atoms))
    {
        let mut w = Vec::with_capacity(rows * k * k);
        for &t in &tz {
            // flex's sub, abs, neg, add_scalar(1), clamp(0, 1), in that order.
            w.extend(at.iter().map(|&a| (-(t - a).abs() + 1.0).clamp(0.0, 1.0)));
        }
        let data = burn::tensor::TensorData::new(w, [rows, k, k]);
        return Tensor::from_data(data, &tz_atoms.device());
    }
    split_weights(tz_atoms.unsqueeze_dim::<3>(2) - atoms.unsqueeze_dim::<3>(0))
}

/// `clip(1 − |d|, 0, 1)` elementwise, `d` a point's offset from an atom in atom units: the
/// share of the point's mass that atom gets (C51's projection, two-hot).
fn split_weights<const D: usize>(offset: Tensor<D>) -> Tensor<D> {
    offset.abs().neg().add_scalar(1.0).clamp(0.0, 1.0)
}

fn is_terminal(terminal: Tensor<1>) -> Tensor<1, Bool> {
    terminal.greater_elem(0.5)
}

/// Termination-success probability `(R₋ + r)/(R₋ + R₊)` (Definition 4.3), elementwise.
fn termination_success<const D: usize>(reward: Tensor<D>, range: RewardRange) -> Tensor<D> {
    reward.sub_scalar(range.lo).div_scalar(range.hi - range.lo)
}

/// `(Σ_{k<j} γ^k x_k, γ^j)` per row of a masked segment (`j` = the number of ones).
fn discounted_segment(x: Tensor<2>, mask: Tensor<2>, gamma: f64) -> (Tensor<1>, Tensor<1>) {
    let [rows, n] = x.dims();
    let device = x.device();
    let inside = mask.greater_elem(0.5);
    let powers = row((0..n).map(|k| gamma.powi(k as i32)), &device);
    let total = (x.mask_fill(inside.clone().bool_not(), 0.0) * powers)
        .sum_dim(1)
        .squeeze_dim::<1>(1);
    let j = inside.float().sum_dim(1).squeeze_dim::<1>(1);
    let discount = Tensor::<1>::full([rows], gamma, &device).powf(j);
    (total, discount)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Device;
    use burn::tensor::TensorData;

    /// C51's one-pass weights are the tensor form's bit for bit, at the support's ends,
    /// on atoms, between them and for a NaN target; and the comparison can fail.
    #[test]
    fn one_pass_projection_weights_equal_the_tensor_form() {
        let device = Device::flex();
        let k = 11;
        let mut tz: Vec<f32> = (0..7 * k).map(|i| (i as f32 * 0.37) % 10.0).collect();
        tz[..4].copy_from_slice(&[0.0, 10.0, 3.0, 2.5]);
        tz[5] = f32::NAN;
        let tz = Tensor::<2>::from_data(TensorData::new(tz, [7, k]), &device);
        let atoms = row((0..k).map(|i| i as f64), &device);
        let bits = |t: Tensor<3>| -> Vec<u32> {
            let v: Vec<f32> = t.into_data().try_into_vec().unwrap();
            v.into_iter().map(f32::to_bits).collect()
        };
        let tensor_form = bits(projection_weights(tz.clone(), atoms.clone(), false));
        let one_pass = bits(projection_weights(tz.clone(), atoms.clone(), true));
        assert_eq!(tensor_form.len(), 7 * k * k);
        for (i, (&a, &b)) in tensor_form.iter().zip(&one_pass).enumerate() {
            let (u, v) = (f32::from_bits(a), f32::from_bits(b));
            // A NaN stays NaN (its sign bit is not kept by the compiler's arithmetic).
            assert!(a == b || (u.is_nan() && v.is_nan()), "{i}: {u} against {v}");
        }
        assert!(f32::from_bits(one_pass[5 * k]).is_nan());
        // One rounding apart (the offset scaled by 1 + 2⁻²³) is told apart.
        let nudged = tz.mul_scalar(1.0 + f64::from(f32::EPSILON));
        assert!(bits(projection_weights(nudged, atoms, false)) != tensor_form);
    }
}
