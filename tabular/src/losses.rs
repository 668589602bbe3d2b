//! The critic losses of the value-learning rules, with their gradients with respect to
//! the critic's raw outputs (one definition each; the deep losses are tested against
//! these).

use statrs::function::gamma::{digamma, ln_gamma};

/// MSE `½(x − y)²` and its gradient `x − y` (TD).
pub fn mse(x: f64, y: f64) -> (f64, f64) {
    let d = x - y;
    (0.5 * d * d, d)
}

/// Binary cross-entropy on a logit with a soft target `y ∈ [0, 1]`:
/// `−y log σ(z) − (1−y) log(1−σ(z)) = softplus(z) − y z`, gradient `σ(z) − y` (Ps⁺).
pub fn bce_with_logit(z: f64, y: f64) -> (f64, f64) {
    // One exponential serves both: e = exp(−|z|), softplus(z) = max(z, 0) + ln(1 + e),
    // σ(z) = 1/(1 + e) for z ≥ 0 and e/(1 + e) otherwise.
    let e = (-z.abs()).exp();
    let softplus = z.max(0.0) + e.ln_1p();
    let sigma = if z >= 0.0 {
        1.0 / (1.0 + e)
    } else {
        e / (1.0 + e)
    };
    (softplus - y * z, sigma - y)
}

/// Softmax of logits, shifted by the maximum for stability, written into `out`.
pub fn softmax_into(logits: &[f64], out: &mut [f64]) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut total = 0.0;
    for (o, &z) in out.iter_mut().zip(logits) {
        *o = (z - max).exp();
        total += *o;
    }
    out.iter_mut().for_each(|o| *o /= total);
}

/// Cross-entropy `−Σ t_k log softmax(z)_k` of logits against target probabilities, with
/// gradient `softmax(z) − t` written into `grad` (HL-Gauss, C51, two-hot).
pub fn cross_entropy_logits(logits: &[f64], target: &[f64], grad: &mut [f64]) -> f64 {
    softmax_into(logits, grad);
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let log_total = logits.iter().map(|z| (z - max).exp()).sum::<f64>().ln() + max;
    let mut loss = 0.0;
    for ((g, &t), &z) in grad.iter_mut().zip(target).zip(logits) {
        if t > 0.0 {
            loss -= t * (z - log_total);
        }
        *g -= t;
    }
    loss
}

/// `KL(Beta(α*, β*) ‖ Beta(α, β))` (the β-KL critic's forward KL, Section 4.6) and its
/// gradient with respect to `(α, β)`.
pub fn beta_kl(target: (f64, f64), online: (f64, f64)) -> (f64, [f64; 2]) {
    let ((a1, b1), (a2, b2)) = (target, online);
    let ln_beta = |a: f64, b: f64| ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b);
    let psi_sum = digamma(a1 + b1);
    let kl = ln_beta(a2, b2) - ln_beta(a1, b1)
        + (a1 - a2) * digamma(a1)
        + (b1 - b2) * digamma(b1)
        + (a2 - a1 + b2 - b1) * psi_sum;
    let psi_online = digamma(a2 + b2);
    let grad = [
        digamma(a2) - psi_online - digamma(a1) + psi_sum,
        digamma(b2) - psi_online - digamma(b1) + psi_sum,
    ];
    (kl, grad)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finite_difference(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-6 * (1.0 + x.abs());
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn gradients_match_finite_differences() {
        for (z, y) in [(-3.0, 0.2), (0.0, 0.9), (4.0, 0.5)] {
            let g = bce_with_logit(z, y).1;
            assert!((g - finite_difference(|z| bce_with_logit(z, y).0, z)).abs() < 1e-7);
        }
        let logits = [0.3, -1.2, 2.0, 0.0];
        let target = [0.1, 0.2, 0.3, 0.4];
        let mut grad = [0.0; 4];
        cross_entropy_logits(&logits, &target, &mut grad);
        for k in 0..4 {
            let f = |x: f64| {
                let mut l = logits;
                l[k] = x;
                cross_entropy_logits(&l, &target, &mut [0.0; 4])
            };
            assert!((grad[k] - finite_difference(f, logits[k])).abs() < 1e-7);
        }
        let (_, g) = beta_kl((3.0, 5.0), (1.5, 2.5));
        let fa = |a: f64| beta_kl((3.0, 5.0), (a, 2.5)).0;
        let fb = |b: f64| beta_kl((3.0, 5.0), (1.5, b)).0;
        assert!((g[0] - finite_difference(fa, 1.5)).abs() < 1e-6);
        assert!((g[1] - finite_difference(fb, 2.5)).abs() < 1e-6);
    }

    #[test]
    fn losses_are_minimal_at_the_target() {
        assert!(beta_kl((3.0, 5.0), (3.0, 5.0)).0.abs() < 1e-12);
        assert!(beta_kl((3.0, 5.0), (2.0, 5.0)).0 > 0.0);
        let y: f64 = 0.3;
        let at = bce_with_logit((y / (1.0 - y)).ln(), y);
        assert!(at.1.abs() < 1e-12);
    }
}
