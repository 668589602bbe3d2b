//! The Bayesian actor update of Section 4.4 (Theorem 4.5).
//!
//! For one state `s` with reference policy `π(·|s)` and action-conditioned success
//! function `P(a) = P^π(s⁺|s, a) > 0`, the tempered objective
//! `J^T(μ) = E_{a∼μ}[log P(a)] − T · KL(μ ‖ π)` is Eq. (7) at `T = 1`.

/// The posterior `μ*(a) = π(a) P(a) / Σ_b π(b) P(b)` (Theorem 4.5).
pub fn posterior(pi: &[f64], p: &[f64]) -> Vec<f64> {
    tempered_posterior(pi, p, 1.0)
}

/// The maximiser of `J^T`, `μ_T(a) ∝ π(a) P(a)^{1/T}` (first-order condition of the
/// Lagrangian in Appendix C.2 with the KL weighted by `T`).
pub fn tempered_posterior(pi: &[f64], p: &[f64], temperature: f64) -> Vec<f64> {
    let w: Vec<f64> = pi
        .iter()
        .zip(p)
        .map(|(&q, &x)| {
            if q > 0.0 {
                q * x.powf(1.0 / temperature)
            } else {
                0.0
            }
        })
        .collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|x| x / total).collect()
}

/// `J^T(μ) = Σ_a μ(a) log P(a) − T Σ_a μ(a) log(μ(a)/π(a))` with `0 log 0 = 0`;
/// `−∞` if `μ` puts mass where `π` has none.
pub fn objective(mu: &[f64], pi: &[f64], p: &[f64], temperature: f64) -> f64 {
    let mut j = 0.0;
    for ((&m, &q), &x) in mu.iter().zip(pi).zip(p) {
        if m == 0.0 {
            continue;
        }
        if q == 0.0 {
            return f64::NEG_INFINITY;
        }
        j += m * x.ln() - temperature * m * (m / q).ln();
    }
    j
}

/// A numerical maximiser of `J^T` over distributions supported on `supp π` that knows
/// nothing of the closed form: entropic mirror ascent (multiplicative updates) on a
/// central-difference gradient of [`objective`], from the uniform distribution.
pub fn maximise_numerically(pi: &[f64], p: &[f64], temperature: f64) -> Vec<f64> {
    let support: Vec<usize> = (0..pi.len()).filter(|&a| pi[a] > 0.0).collect();
    let mut mu = vec![0.0; pi.len()];
    for &a in &support {
        mu[a] = 1.0 / support.len() as f64;
    }
    let step = 0.5 / temperature;
    for _ in 0..10_000 {
        let mut next = mu.clone();
        for &a in &support {
            let h = 1e-4 * mu[a];
            let (mut up, mut down) = (mu.clone(), mu.clone());
            up[a] += h;
            down[a] -= h;
            let grad = (objective(&up, pi, p, temperature) - objective(&down, pi, p, temperature))
                / (2.0 * h);
            next[a] = mu[a] * (step * grad).exp();
        }
        let total: f64 = next.iter().sum();
        next.iter_mut().for_each(|x| *x /= total);
        let change = next
            .iter()
            .zip(&mu)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        mu = next;
        if change < 1e-15 {
            break;
        }
    }
    mu
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn posterior_maximises_eq_7_on_an_example() {
        let pi = [0.2, 0.5, 0.3];
        let p = [0.9, 0.1, 0.5];
        let mu = posterior(&pi, &p);
        let marginal: f64 = pi.iter().zip(&p).map(|(a, b)| a * b).sum();
        assert!((objective(&mu, &pi, &p, 1.0) - marginal.ln()).abs() < 1e-14);
        assert!(objective(&pi, &pi, &p, 1.0) < objective(&mu, &pi, &p, 1.0));
        let numeric = maximise_numerically(&pi, &p, 1.0);
        for (a, b) in numeric.iter().zip(&mu) {
            assert!((a - b).abs() < 1e-8, "{numeric:?} vs {mu:?}");
        }
    }
}
