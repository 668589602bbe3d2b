//! The tabular softmax actor for control: SAC-style ascent of the critic's readout
//! with an entropy bonus, or the closed-form Bayesian update of Theorem 4.5.

use crate::bayes::posterior;
use crate::losses::softmax_into;
use crate::mdp::Policy;

/// `π(a|s) = softmax(θ(s, ·))`.
pub struct Actor {
    m: usize,
    logits: Vec<f64>,
    probs: Vec<f64>,
}

impl Actor {
    /// The uniform policy over `actions` in every one of `states`.
    pub fn uniform(states: usize, actions: usize) -> Self {
        Self {
            m: actions,
            logits: vec![0.0; states * actions],
            probs: vec![1.0 / actions as f64; states * actions],
        }
    }

    /// `π(·|s)`.
    pub fn row(&self, s: usize) -> &[f64] {
        &self.probs[s * self.m..(s + 1) * self.m]
    }

    fn refresh(&mut self, s: usize) {
        let range = s * self.m..(s + 1) * self.m;
        softmax_into(&self.logits[range.clone()], &mut self.probs[range]);
    }

    /// One gradient step on `E_{a∼π}[f(a)] + α H(π(·|s))`:
    /// `∂/∂θ_b = π_b (f_b − E_π f) − α π_b (log π_b + H)`.
    pub fn ascend(&mut self, s: usize, readouts: &[f64], lr: f64, entropy: f64) {
        let pi = self.row(s).to_vec();
        let mean: f64 = pi.iter().zip(readouts).map(|(p, f)| p * f).sum();
        let h: f64 = -pi
            .iter()
            .filter(|&&p| p > 0.0)
            .map(|p| p * p.ln())
            .sum::<f64>();
        for (b, (&p, &f)) in pi.iter().zip(readouts).enumerate() {
            let log_p = if p > 0.0 { p.ln() } else { 0.0 };
            self.logits[s * self.m + b] += lr * (p * (f - mean) - entropy * p * (log_p + h));
        }
        self.refresh(s);
    }

    /// The Bayesian update of Section 4.4: `π(·|s) ← π·P̂(s⁺|s,·)/Σ π P̂` (Theorem 4.5).
    pub fn bayes(&mut self, s: usize, success: &[f64]) {
        let post = posterior(self.row(s), success);
        for (b, p) in post.iter().enumerate() {
            self.logits[s * self.m + b] = p.max(1e-300).ln();
        }
        self.refresh(s);
    }

    /// The current policy.
    pub fn policy(&self) -> Policy {
        Policy::from_flat(self.m, self.probs.clone()).expect("softmax rows are distributions")
    }
}
