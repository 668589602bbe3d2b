//! Theorem 4.5: the posterior `π·P/ΣπP` maximises `J_s` of Eq. (7), with maximum
//! `log P^π(s⁺|s)`; the temperature on the KL is fixed at 1.

use super::{Case, Check, Measured};
use crate::bayes::{maximise_numerically, objective, posterior, tempered_posterior};
use crate::evaluation::evaluate_success;
use crate::linalg::Solver;
use crate::success_mdp::SuccessMdp;
use rand::Rng;

pub const POSTERIOR: Check = Check {
    name: "theorem_4_5_posterior",
    tolerance: 1e-9,
    unit: "absolute",
    measure: posterior_is_maximal,
};

pub const NUMERICAL_OPTIMISER: Check = Check {
    name: "theorem_4_5_numerical_optimiser",
    tolerance: 1e-6,
    unit: "absolute",
    measure: numerical_optimiser,
};

pub const TEMPERATURE: Check = Check {
    name: "theorem_4_5_temperature",
    tolerance: 1e-6,
    unit: "absolute",
    measure: temperature,
};

/// At most this many states per case (spread over the state space) are examined.
pub const STATES_PER_CASE: usize = 8;
/// Random distributions compared against the posterior in each state.
pub const RANDOM_MU: usize = 32;
/// Temperatures other than 1 at which the maximiser must move.
pub const TEMPERATURES: [f64; 2] = [0.5, 2.0];

/// One state's reference policy `π(·|s)`, `P(a) = P^π(s⁺|s,a)` and `P^π(s⁺|s)`.
struct StateProblem {
    state: usize,
    pi: Vec<f64>,
    p: Vec<f64>,
    marginal: f64,
}

/// The states of the case that satisfy Theorem 4.5's hypothesis `P^π(s⁺|s,a) > 0` on
/// the support of `π(·|s)` (`1e-12` is treated as 0).
fn problems(case: &Case) -> Vec<StateProblem> {
    let (n, m) = (case.mdp.states(), case.mdp.actions());
    let exact = evaluate_success(
        &SuccessMdp::asymmetric(&case.mdp),
        &case.policy,
        Solver::Faer,
    );
    let stride = n.div_ceil(STATES_PER_CASE).max(1);
    (0..n)
        .step_by(stride)
        .filter_map(|s| {
            let pi = case.policy.row(s).to_vec();
            let p = exact.q_success[s * m..(s + 1) * m].to_vec();
            let positive = pi.iter().zip(&p).all(|(&q, &x)| q == 0.0 || x > 1e-12);
            positive.then(|| StateProblem {
                state: s,
                pi,
                p,
                marginal: exact.success[s],
            })
        })
        .collect()
}

/// A uniform draw from the simplex on the support of `pi`.
fn random_distribution(pi: &[f64], rng: &mut impl Rng) -> Vec<f64> {
    let w: Vec<f64> = pi
        .iter()
        .map(|&q| {
            if q > 0.0 {
                -(1.0 - rng.random::<f64>()).ln()
            } else {
                0.0
            }
        })
        .collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|x| x / total).collect()
}

/// `|J_s(μ*) − log P^π(s⁺|s)|`, and how much any of [`RANDOM_MU`] random distributions
/// (and small perturbations of `μ*`) exceeds `J_s(μ*)`.
pub fn posterior_is_maximal(case: &Case) -> Measured {
    let mut rng = case.rng();
    let mut pairs = Vec::new();
    for prob in problems(case) {
        let mu_star = posterior(&prob.pi, &prob.p);
        let best = objective(&mu_star, &prob.pi, &prob.p, 1.0);
        pairs.push((
            (best - prob.marginal.ln()).abs(),
            format!("J_s(μ*) − log P(s⁺|s) at state {}", prob.state),
        ));
        for k in 0..RANDOM_MU {
            let random = random_distribution(&prob.pi, &mut rng);
            // Every fourth draw is a perturbation of μ*, probing its neighbourhood.
            let eps = [1.0, 1e-2, 1e-4, 1.0][k % 4];
            let mu: Vec<f64> = mu_star
                .iter()
                .zip(&random)
                .map(|(a, b)| (1.0 - eps) * a + eps * b)
                .collect();
            let excess = objective(&mu, &prob.pi, &prob.p, 1.0) - best;
            pairs.push((
                excess.max(0.0),
                format!("random μ beats μ* at state {}", prob.state),
            ));
        }
    }
    Measured::worst(pairs)
}

/// `max_a |μ_num(a) − μ*(a)|` for the numerical maximiser of `J_s`.
pub fn numerical_optimiser(case: &Case) -> Measured {
    Measured::worst(problems(case).into_iter().map(|prob| {
        let numeric = maximise_numerically(&prob.pi, &prob.p, 1.0);
        let exact = posterior(&prob.pi, &prob.p);
        let d = numeric
            .iter()
            .zip(&exact)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        (d, format!("state {}", prob.state))
    }))
}

/// At `T ∈ {0.5, 2}` the numerical maximiser of `E log P − T·KL` matches
/// `π P^{1/T}/Z` (the error), and wherever `P(s⁺|s,·)` varies over the support by more
/// than `1e-3` the posterior is strictly beaten at that temperature (else a violation).
pub fn temperature(case: &Case) -> Measured {
    let mut pairs = Vec::new();
    let mut violation = None;
    for prob in problems(case) {
        let mu_star = posterior(&prob.pi, &prob.p);
        let on_support = prob
            .pi
            .iter()
            .zip(&prob.p)
            .filter(|(q, _)| **q > 0.0)
            .map(|(_, &x)| x);
        let spread = on_support.clone().fold(f64::NEG_INFINITY, f64::max)
            - on_support.fold(f64::INFINITY, f64::min);
        for t in TEMPERATURES {
            let numeric = maximise_numerically(&prob.pi, &prob.p, t);
            let closed = tempered_posterior(&prob.pi, &prob.p, t);
            let d = numeric
                .iter()
                .zip(&closed)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            pairs.push((d, format!("T = {t}, state {}", prob.state)));
            let gain = objective(&numeric, &prob.pi, &prob.p, t)
                - objective(&mu_star, &prob.pi, &prob.p, t);
            if spread > 1e-3 && gain <= 1e-13 && violation.is_none() {
                violation = Some(format!(
                    "at T = {t}, state {} the posterior is still optimal (gain {gain:e})",
                    prob.state
                ));
            }
        }
    }
    let mut out = Measured::worst(pairs);
    out.violation = violation;
    out
}
