//! Monte Carlo estimates with confidence intervals: the success probability by
//! simulating the explicit success MDP, and the discounted return (1) by simulating
//! the original MDP.

use crate::mdp::{Mdp, Policy};
use crate::success_mdp::SuccessMdp;
use rand::Rng;
use statrs::distribution::{Beta, ContinuousCDF, StudentsT};

/// A point estimate with a two-sided confidence interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub estimate: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
    /// `|x − estimate|` in units of the half-width on `x`'s side (≤ 1 inside). A side
    /// of zero width (all trials succeeded or failed) counts as `1e-12` wide, the
    /// round-off level of exact probabilities, so `x` equal to the estimate up to
    /// round-off stays inside.
    pub fn normalised_distance(&self, x: f64) -> f64 {
        let half = if x >= self.estimate {
            self.hi - self.estimate
        } else {
            self.estimate - self.lo
        };
        (x - self.estimate).abs() / half.max(1e-12)
    }
}

/// Exact (Clopper–Pearson) interval for a binomial proportion, coverage `≥ 1 − α`.
pub fn clopper_pearson(successes: u64, trials: u64, alpha: f64) -> Interval {
    assert!(trials > 0 && successes <= trials);
    let (k, n) = (successes as f64, trials as f64);
    let lo = if successes == 0 {
        0.0
    } else {
        Beta::new(k, n - k + 1.0)
            .expect("positive shape")
            .inverse_cdf(alpha / 2.0)
    };
    let hi = if successes == trials {
        1.0
    } else {
        Beta::new(k + 1.0, n - k)
            .expect("positive shape")
            .inverse_cdf(1.0 - alpha / 2.0)
    };
    Interval {
        estimate: k / n,
        lo,
        hi,
    }
}

/// Student-t interval for a mean from samples, widened by a known bias bound `bias`.
pub fn t_interval(samples: &[f64], alpha: f64, bias: f64) -> Interval {
    let n = samples.len() as f64;
    assert!(n >= 2.0, "a t-interval needs at least two samples");
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let t = StudentsT::new(0.0, 1.0, n - 1.0)
        .expect("n − 1 > 0 degrees of freedom")
        .inverse_cdf(1.0 - alpha / 2.0);
    let half = t * (var / n).sqrt() + bias;
    Interval {
        estimate: mean,
        lo: mean - half,
        hi: mean + half,
    }
}

/// Index drawn from a probability row by inversion of one uniform.
pub(crate) fn sample_index(row: &[f64], rng: &mut impl Rng) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (i, &p) in row.iter().enumerate() {
        acc += p;
        if u < acc {
            return i;
        }
    }
    // Round-off left `u` beyond the cumulative sum: take the last non-zero entry.
    row.iter().rposition(|&p| p > 0.0).unwrap_or(row.len() - 1)
}

/// Number of `episodes` from `start` that the success MDP absorbs in `s⁺` under `π`.
pub fn simulate_success(
    chain: &SuccessMdp,
    policy: &Policy,
    start: usize,
    episodes: u64,
    rng: &mut impl Rng,
) -> u64 {
    let (plus, minus) = (chain.success(), chain.failure());
    let mut wins = 0;
    for _ in 0..episodes {
        let mut s = start;
        while s != plus && s != minus {
            let a = sample_index(policy.row(s), rng);
            s = sample_index(chain.next(s, a), rng);
        }
        wins += u64::from(s == plus);
    }
    wins
}

/// Steps after which the discounted tail is at most `tolerance`:
/// `γ^H · max|r|/(1−γ) ≤ tolerance`.
pub fn truncation_horizon(gamma: f64, max_abs_reward: f64, tolerance: f64) -> usize {
    if gamma == 0.0 || max_abs_reward == 0.0 {
        return 1;
    }
    let h = (tolerance * (1.0 - gamma) / max_abs_reward).ln() / gamma.ln();
    h.ceil().max(1.0) as usize
}

/// Discounted returns `Σ_{t<min(τ,H)} γ^t r_t` of `episodes` rollouts from `start`.
pub fn simulate_returns(
    mdp: &Mdp,
    policy: &Policy,
    start: usize,
    episodes: usize,
    horizon: usize,
    rng: &mut impl Rng,
) -> Vec<f64> {
    (0..episodes)
        .map(|_| {
            let (mut s, mut discount, mut total) = (start, 1.0, 0.0);
            for _ in 0..horizon {
                if mdp.is_terminal(s) {
                    break;
                }
                let a = sample_index(policy.row(s), rng);
                total += discount * mdp.reward(s, a);
                discount *= mdp.gamma();
                s = sample_index(mdp.next(s, a), rng);
            }
            total
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clopper_pearson_matches_known_values() {
        // Reference values from the exact binomial (Clopper–Pearson 1934) tables.
        let ci = clopper_pearson(5, 10, 0.05);
        assert!((ci.lo - 0.187_086_5).abs() < 1e-6, "{ci:?}");
        assert!((ci.hi - 0.812_913_5).abs() < 1e-6, "{ci:?}");
        let zero = clopper_pearson(0, 10, 0.05);
        assert_eq!(zero.lo, 0.0);
        assert!((zero.hi - 0.308_497_2).abs() < 1e-6);
    }

    #[test]
    fn horizon_bounds_the_tail() {
        let h = truncation_horizon(0.9, 2.0, 1e-9);
        assert!(0.9f64.powi(h as i32) * 2.0 / 0.1 <= 1e-9);
        assert!(0.9f64.powi(h as i32 - 1) * 2.0 / 0.1 > 1e-9);
    }
}
