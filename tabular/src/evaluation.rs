//! Exact policy evaluation by dense linear solves.
//!
//! In the original MDP, `(I − γ P^π) V^π = r^π` (Bellman equation (2)) and
//! `Q^π = r + γ P V^π`. In the explicit success MDP, `P^π(s⁺|·)` on the original states
//! solves `(I − M^π) x = b^π`, where `M^π` is the chain restricted to the original states
//! and `b^π` the one-step probability of entering `s⁺`; then
//! `P^π(s⁺|s,a) = T(s⁺|s,a) + Σ_{s'} T(s'|s,a) x(s')`.

use crate::linalg::{Solver, solve};
use crate::mdp::{Mdp, Policy};
use crate::success_mdp::SuccessMdp;

/// `V^π` and `Q^π` of the original MDP.
#[derive(Clone, Debug)]
pub struct ValueEvaluation {
    /// `V^π(s)`.
    pub value: Vec<f64>,
    /// `Q^π(s, a)` at `s·m + a`.
    pub q: Vec<f64>,
}

/// `P^π(s⁺|s)` and `P^π(s⁺|s, a)` of the success MDP, on the original states.
#[derive(Clone, Debug)]
pub struct SuccessEvaluation {
    /// `P^π(s⁺|s)`.
    pub success: Vec<f64>,
    /// `P^π(s⁺|s, a)` at `s·m + a`.
    pub q_success: Vec<f64>,
}

/// Solves `x = b^π + M^π x` on the `n` states, where each `(s, a)` contributes
/// `(b(s, a), M(s, a, ·))` weighted by `π(a|s)`: the one linear system behind both
/// evaluations.
fn solve_policy_system<'a>(
    n: usize,
    m: usize,
    policy: &Policy,
    solver: Solver,
    step: impl Fn(usize, usize) -> (f64, &'a [f64], f64),
) -> Vec<f64> {
    let mut a = vec![0.0; n * n];
    let mut b = vec![0.0; n];
    for s in 0..n {
        a[s * n + s] = 1.0;
        for act in 0..m {
            let pi = policy.prob(s, act);
            if pi == 0.0 {
                continue;
            }
            let (immediate, row, scale) = step(s, act);
            b[s] += pi * immediate;
            for (j, &p) in row.iter().enumerate() {
                a[s * n + j] -= scale * pi * p;
            }
        }
    }
    solve(solver, &a, &b)
}

/// `V^π` and `Q^π` by one LU solve of `(I − γ P^π) V = r^π`.
pub fn evaluate_value(mdp: &Mdp, policy: &Policy, solver: Solver) -> ValueEvaluation {
    let (n, m, gamma) = (mdp.states(), mdp.actions(), mdp.gamma());
    let value = solve_policy_system(n, m, policy, solver, |s, act| {
        (mdp.reward(s, act), mdp.next(s, act), gamma)
    });
    ValueEvaluation {
        q: q_from(n, m, |s, act| {
            mdp.reward(s, act) + gamma * dot(mdp.next(s, act), &value)
        }),
        value,
    }
}

/// `P^π(s⁺|·)` and `P^π(s⁺|·,·)` by one LU solve on the explicit success MDP.
pub fn evaluate_success(chain: &SuccessMdp, policy: &Policy, solver: Solver) -> SuccessEvaluation {
    let (n, m, plus) = (chain.original_states(), chain.actions(), chain.success());
    let success = solve_policy_system(n, m, policy, solver, |s, act| {
        let row = chain.next(s, act);
        (row[plus], &row[..n], 1.0)
    });
    SuccessEvaluation {
        q_success: q_from(n, m, |s, act| {
            let row = chain.next(s, act);
            row[plus] + dot(&row[..n], &success)
        }),
        success,
    }
}

fn q_from(n: usize, m: usize, f: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    (0..n * m).map(|i| f(i / m, i % m)).collect()
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
