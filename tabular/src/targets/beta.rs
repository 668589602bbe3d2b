//! The Beta moment-matched target of the β-KL success critic (Section 4.6).

use crate::reward_range::RewardRange;
use crate::targets::readout::{beta_mean, beta_variance};

/// The projected target `Beta(α*, β*)` with its matched moments.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaTarget {
    /// `m* = p₊ + γ μ'`.
    pub mean: f64,
    /// `v* = p₊(1 − m*)² + p₋(m*)² + γ((μ' − m*)² + v')` (law of total variance).
    pub var: f64,
    /// `ν* = max(ν_floor, m*(1 − m*)/v* − 1)`.
    pub nu: f64,
    /// `α* = m* ν*`.
    pub alpha: f64,
    /// `β* = (1 − m*) ν*`.
    pub beta: f64,
}

/// Mean and variance of a success-probability distribution: what the β-KL critic
/// aggregates over ensemble members and next actions (mixtures average first and
/// second moments).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaMoments {
    pub mean: f64,
    pub var: f64,
}

impl BetaMoments {
    /// The moments of `Beta(α, β)` (Section 4.5).
    pub fn of(alpha: f64, beta: f64) -> Self {
        Self {
            mean: beta_mean(alpha, beta),
            var: beta_variance(alpha, beta),
        }
    }

    /// The moments of the mixture `Σ w_i D_i` (weights summing to 1).
    pub fn mixture(parts: impl IntoIterator<Item = (f64, BetaMoments)>) -> Self {
        let (mut mean, mut second) = (0.0, 0.0);
        for (w, d) in parts {
            mean += w * d.mean;
            second += w * (d.var + d.mean * d.mean);
        }
        Self {
            mean,
            var: (second - mean * mean).max(0.0),
        }
    }
}

/// Moment-matched Beta target for a transition `(s, a, r, s')` whose next-state
/// distribution (from the target network) has moments `next`.
///
/// `p₊ = (1−γ)(R₋ + r)/(R₋ + R₊)` and `p₋ = (1 − γ) − p₊` are the termination branches.
/// When `s'` is terminal its success probability is exactly `R₋/(R₋ + R₊)`
/// (Definition 4.3), so the continuation branch has `μ' = R₋/(R₋+R₊)`, `v' = 0`.
/// The floor `ν_floor` keeps `α*, β*` positive when `v*` approaches or exceeds
/// `m*(1 − m*)` (then `m*(1−m*)/v* − 1 ≤ 0`).
pub fn beta_target(
    reward: f64,
    terminal: bool,
    next: BetaMoments,
    gamma: f64,
    range: RewardRange,
    nu_floor: f64,
) -> BetaTarget {
    let (mu_next, v_next) = if terminal {
        (range.terminal_success(), 0.0)
    } else {
        (next.mean, next.var)
    };
    let p_plus = (1.0 - gamma) * range.termination_success(reward);
    let p_minus = (1.0 - gamma) - p_plus;
    let mean = p_plus + gamma * mu_next;
    let var = p_plus * (1.0 - mean).powi(2)
        + p_minus * mean.powi(2)
        + gamma * ((mu_next - mean).powi(2) + v_next);
    let nu = (mean * (1.0 - mean) / var - 1.0).max(nu_floor);
    BetaTarget {
        mean,
        var,
        nu,
        alpha: mean * nu,
        beta: (1.0 - mean) * nu,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_equal_those_of_the_three_branch_mixture() {
        // Independent computation: E[X] and E[X²] of the mixture
        // {1 w.p. p₊, 0 w.p. p₋, Beta(α', β') w.p. γ}.
        let range = RewardRange::new(-1.0, 2.0).unwrap();
        for (r, a, b, g) in [
            (0.5, 3.0, 2.0, 0.9),
            (-1.0, 0.5, 7.0, 0.99),
            (2.0, 40.0, 1.0, 0.3),
        ] {
            let t = beta_target(r, false, BetaMoments::of(a, b), g, range, 0.0);
            let p_plus = (1.0 - g) * range.termination_success(r);
            let mu = a / (a + b);
            let second = mu * (a + 1.0) / (a + b + 1.0);
            let ex = p_plus + g * mu;
            let ex2 = p_plus + g * second;
            assert!((t.mean - ex).abs() < 1e-14);
            assert!((t.var - (ex2 - ex * ex)).abs() < 1e-14);
        }
    }

    #[test]
    fn floor_binds_and_parameters_follow_mean_and_concentration() {
        let range = RewardRange::new(0.0, 1.0).unwrap();
        let t = beta_target(0.5, false, BetaMoments::of(1.0, 1.0), 0.99, range, 4.0);
        assert!(t.nu >= 4.0);
        assert!((t.alpha + t.beta - t.nu).abs() < 1e-12);
        assert!((t.alpha / t.nu - t.mean).abs() < 1e-12);
        // A sharp next-state Beta gives a concentration above a low floor.
        let sharp = beta_target(0.5, false, BetaMoments::of(500.0, 500.0), 0.99, range, 1.0);
        assert!(
            sharp.nu > 1.0
                && (sharp.nu - (sharp.mean * (1.0 - sharp.mean) / sharp.var - 1.0)).abs() < 1e-9
        );
    }

    #[test]
    fn mixture_moments_follow_the_law_of_total_variance() {
        let a = BetaMoments::of(2.0, 3.0);
        let b = BetaMoments::of(9.0, 1.0);
        let m = BetaMoments::mixture([(0.25, a), (0.75, b)]);
        assert!((m.mean - (0.25 * a.mean + 0.75 * b.mean)).abs() < 1e-15);
        let between = 0.25 * (a.mean - m.mean).powi(2) + 0.75 * (b.mean - m.mean).powi(2);
        assert!((m.var - (0.25 * a.var + 0.75 * b.var + between)).abs() < 1e-15);
    }

    #[test]
    fn terminal_next_state_uses_its_exact_success_probability() {
        let range = RewardRange::new(-1.0, 1.0).unwrap();
        let t = beta_target(0.0, true, BetaMoments::of(9.0, 1.0), 0.9, range, 0.0);
        assert!((t.mean - (0.1 * 0.5 + 0.9 * 0.5)).abs() < 1e-15);
    }
}
