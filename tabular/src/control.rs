//! Optimal policies by policy iteration, in the original MDP (maximise `V`) and in the
//! success MDP (maximise `P(s⁺|·)`). Theorem 4.2/4.4 predict the two coincide.

use crate::evaluation::{evaluate_success, evaluate_value};
use crate::linalg::Solver;
use crate::mdp::{Mdp, Policy};
use crate::success_mdp::SuccessMdp;

/// A deterministic optimal policy with its state and action values.
#[derive(Clone, Debug)]
pub struct Optimum {
    /// The chosen action per state.
    pub actions: Vec<usize>,
    /// `V*(s)` or `P*(s⁺|s)`.
    pub values: Vec<f64>,
    /// `Q*(s,a)` or `P*(s⁺|s,a)` at `s·m + a`.
    pub q: Vec<f64>,
    /// Policy-improvement steps taken.
    pub iterations: usize,
}

/// Policy iteration cannot cycle in exact arithmetic; this cap only guards against
/// round-off ping-pong between (near-)tied actions.
const MAX_ITERATIONS: usize = 10_000;

/// Howard's policy iteration: evaluate, switch to a greedy action where it improves by
/// more than `1e-12 × max|q|` (ties keep the current action), until stable.
fn policy_iteration(
    n: usize,
    m: usize,
    mut evaluate: impl FnMut(&Policy) -> (Vec<f64>, Vec<f64>),
) -> Optimum {
    let mut actions = vec![0; n];
    for iterations in 1.. {
        let (values, q) = evaluate(&Policy::deterministic(m, &actions));
        let scale = q.iter().fold(1.0_f64, |acc, x| acc.max(x.abs()));
        let mut changed = false;
        for (s, current) in actions.iter_mut().enumerate() {
            let row = &q[s * m..(s + 1) * m];
            let (best, best_q) =
                row.iter()
                    .enumerate()
                    .fold((*current, row[*current]), |acc, (a, &v)| {
                        if v > acc.1 { (a, v) } else { acc }
                    });
            if best_q > row[*current] + 1e-12 * scale && iterations < MAX_ITERATIONS {
                *current = best;
                changed = true;
            }
        }
        if !changed {
            return Optimum {
                actions,
                values,
                q,
                iterations,
            };
        }
    }
    unreachable!("the loop returns at MAX_ITERATIONS at the latest")
}

/// `π*` maximising `V` in the original MDP.
pub fn optimal_value(mdp: &Mdp) -> Optimum {
    policy_iteration(mdp.states(), mdp.actions(), |pi| {
        let e = evaluate_value(mdp, pi, Solver::Faer);
        (e.value, e.q)
    })
}

/// `π*` maximising `P(s⁺|·)` in the success MDP.
pub fn optimal_success(chain: &SuccessMdp) -> Optimum {
    policy_iteration(chain.original_states(), chain.actions(), |pi| {
        let e = evaluate_success(chain, pi, Solver::Faer);
        (e.success, e.q_success)
    })
}
