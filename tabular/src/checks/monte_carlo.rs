//! Monte Carlo against the exact solution: simulated success rates of the explicit
//! success MDP and simulated discounted returns of the original MDP fall inside their
//! confidence intervals around the exact `P^π(s⁺|s)` and `V^π(s)`.
//!
//! False-failure rate: each interval has level `1 − α` with `α = 1e-6` (Clopper–Pearson
//! for success counts, Student-t for returns, widened by the truncation bias bound), so
//! a run over `k` intervals fails spuriously with probability at most `k·1e-6`
//! (Bonferroni); `verify --mdps 200` checks 800 intervals, at most 0.08%. Runs are
//! seeded, so a given seed passes or fails deterministically.

use super::{Case, Check, Measured};
use crate::evaluation::{evaluate_success, evaluate_value};
use crate::linalg::Solver;
use crate::monte_carlo::{
    clopper_pearson, simulate_returns, simulate_success, t_interval, truncation_horizon,
};
use crate::success_mdp::SuccessMdp;
use rand::Rng;

/// Per-interval significance level.
pub const ALPHA: f64 = 1e-6;
/// Episodes per start state and estimator.
pub const EPISODES: usize = 1000;
/// Start states sampled per case.
pub const STARTS: usize = 2;
/// Simulation discount cap: an episode of the success MDP lasts `1/(1−γ)` steps on
/// average, so cases with larger `γ` are simulated at `γ = 0.9` (the exact values are
/// recomputed at that `γ`; the identity under test holds for every `γ`).
pub const GAMMA_CAP: f64 = 0.9;

pub const CHECK: Check = Check {
    name: "monte_carlo_within_ci",
    tolerance: 1.0,
    unit: "CI half-widths",
    measure,
};

/// Largest `|estimate − exact|` in units of the interval's half-width (≤ 1 inside).
pub fn measure(case: &Case) -> Measured {
    let mut rng = case.rng();
    let mdp = case
        .mdp
        .with_gamma(case.mdp.gamma().min(GAMMA_CAP))
        .expect("a smaller γ keeps the MDP valid");
    let pi = &case.policy;
    let chain = SuccessMdp::asymmetric(&mdp);
    let exact_p = evaluate_success(&chain, pi, Solver::Faer).success;
    let exact_v = evaluate_value(&mdp, pi, Solver::Faer).value;
    let (lo, hi) = (mdp.range().lo, mdp.range().hi);
    let max_abs = lo.abs().max(hi.abs());
    // Truncating the return at H steps biases it by at most γ^H max|r|/(1−γ).
    let bias = 1e-4 * max_abs / (1.0 - mdp.gamma());
    let horizon = truncation_horizon(mdp.gamma(), max_abs, bias);
    let mut pairs = Vec::new();
    for _ in 0..STARTS.min(mdp.states()) {
        let s = rng.random_range(0..mdp.states());
        let wins = simulate_success(&chain, pi, s, EPISODES as u64, &mut rng);
        let ci = clopper_pearson(wins, EPISODES as u64, ALPHA);
        pairs.push((
            ci.normalised_distance(exact_p[s]),
            format!("P(s⁺|s) at state {s}"),
        ));
        let returns = simulate_returns(&mdp, pi, s, EPISODES, horizon, &mut rng);
        let ci = t_interval(&returns, ALPHA, bias);
        // All-equal returns (deterministic chain) give a zero-width interval widened by
        // the bias only; the estimate then equals V up to that bias.
        pairs.push((
            ci.normalised_distance(exact_v[s]),
            format!("V(s) at state {s}"),
        ));
    }
    Measured::worst(pairs)
}
