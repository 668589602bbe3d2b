//! Readouts: from a critic's output to a success probability or a value.

use crate::reward_range::RewardRange;

/// `σ(z) = 1/(1 + e^{−z})`, the Ps⁺ critic's success probability.
pub fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// `log σ(z) = −softplus(−z)`, stable for large `|z|` (the Ps⁺ (log) actor objective).
pub fn log_sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        -(-z).exp().ln_1p()
    } else {
        z - z.exp().ln_1p()
    }
}

/// Value read from a Ps⁺ logit: `V = ((R₋+R₊) σ(z) − R₋)/(1−γ)` (Theorem 4.4 inverted).
pub fn value_from_logit(z: f64, gamma: f64, range: RewardRange) -> f64 {
    range.success_to_value(sigmoid(z), gamma)
}

/// `Σ_k p_k c_k`, the value of a categorical (HL-Gauss or C51) critic.
pub fn categorical_mean(probs: &[f64], centres: &[f64]) -> f64 {
    probs.iter().zip(centres).map(|(p, c)| p * c).sum()
}

/// Beta mean `α/(α + β)` (Section 4.5), what the β-KL actor ascends.
pub fn beta_mean(alpha: f64, beta: f64) -> f64 {
    alpha / (alpha + beta)
}

/// Beta variance `μ(1 − μ)/(ν + 1)` with `ν = α + β` (Section 4.5).
pub fn beta_variance(alpha: f64, beta: f64) -> f64 {
    let mu = beta_mean(alpha, beta);
    mu * (1.0 - mu) / (alpha + beta + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_and_log_sigmoid_are_consistent_and_stable() {
        for z in [-800.0, -20.0, -1.0, 0.0, 2.5, 40.0, 800.0] {
            let s = sigmoid(z);
            assert!((0.0..=1.0).contains(&s));
            if s > 0.0 {
                assert!((s.ln() - log_sigmoid(z)).abs() < 1e-12 * (1.0 + z.abs()));
            }
            assert!(log_sigmoid(z).is_finite());
        }
        assert!((log_sigmoid(-800.0) + 800.0).abs() < 1e-9);
    }

    #[test]
    fn value_readout_inverts_theorem_4_4() {
        let range = RewardRange::new(-2.0, 1.0).unwrap();
        let v = 37.5;
        let p = range.value_to_success(v, 0.99);
        let z = (p / (1.0 - p)).ln();
        assert!((value_from_logit(z, 0.99, range) - v).abs() < 1e-9);
    }
}
