//! The success-function (Ps⁺) target of Eq. (6) under the asymmetric bounds of
//! Definition 4.3, and its `n`-step form.
//!
//! Derivation of the `n`-step form: unrolling the recursion (5) `j` times along a
//! segment `s_0, a_0, r_0, …, s_j` gives
//! `P(s⁺|s_0) = E[(1−γ) Σ_{k<j} γ^k p(r_k) + γ^j P(s⁺|s_j)]` with
//! `p(r) = (R₋ + r)/(R₋ + R₊)`; if `s_j` is terminal, `P(s⁺|s_j) = R₋/(R₋ + R₊)` exactly
//! (Definition 4.3) and replaces the bootstrap. Under Theorem 4.4 this target is the
//! affine image of the `n`-step TD target, `c + (1−γ)/(R₋+R₊) · y_TD`.

use crate::reward_range::RewardRange;

/// `n`-step Ps⁺ target `(1−γ) Σ_{k<j} γ^k p(r_k) + γ^j P̄(s⁺|s_j)`, `j = rewards.len()`,
/// with `P̄(s⁺|s_j) = R₋/(R₋+R₊)` when `s_j` is terminal. Lies in `[0, 1]` whenever the
/// rewards are in `range` and `next_success ∈ [0, 1]`.
pub fn psplus_n_step(
    rewards: &[f64],
    terminal: bool,
    next_success: f64,
    gamma: f64,
    range: RewardRange,
) -> f64 {
    let mut discount = 1.0;
    let mut total = 0.0;
    for &r in rewards {
        total += discount * (1.0 - gamma) * range.termination_success(r);
        discount *= gamma;
    }
    let tail = if terminal {
        range.terminal_success()
    } else {
        next_success
    };
    total + discount * tail
}

/// Eq. (6): `y = (1−γ)(R₋ + r)/(R₋ + R₊) + γ P̄(s⁺|s')`.
pub fn psplus_target(
    reward: f64,
    terminal: bool,
    next_success: f64,
    gamma: f64,
    range: RewardRange,
) -> f64 {
    psplus_n_step(&[reward], terminal, next_success, gamma, range)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::targets::td::td_n_step;

    #[test]
    fn symmetric_target_is_equation_6() {
        let range = RewardRange::symmetric(2.0).unwrap();
        let y = psplus_target(1.0, false, 0.3, 0.9, range);
        assert!((y - (0.1 * (0.5 + 1.0 / 4.0) + 0.9 * 0.3)).abs() < 1e-15);
        let y_term = psplus_target(1.0, true, 0.3, 0.9, range);
        assert!((y_term - (0.1 * 0.75 + 0.9 * 0.5)).abs() < 1e-15);
    }

    #[test]
    fn n_step_target_is_the_affine_image_of_the_td_target() {
        let range = RewardRange::new(-1.0, 3.0).unwrap();
        let gamma = 0.97;
        let rewards = [0.5, -1.0, 2.9, 0.0];
        for terminal in [false, true] {
            let v_next = 17.0;
            let p_next = range.value_to_success(v_next, gamma);
            let td = td_n_step(&rewards, terminal, v_next, gamma);
            let ps = psplus_n_step(&rewards, terminal, p_next, gamma, range);
            assert!((ps - range.value_to_success(td, gamma)).abs() < 1e-14);
        }
    }
}
