//! The Bellman recursion (5) for the success function, and the `n`-step targets, checked
//! against exact solutions.

use super::{Case, Check, Measured, max_abs_diff};
use crate::evaluation::{evaluate_success, evaluate_value};
use crate::linalg::Solver;
use crate::mdp::{Mdp, Policy};
use crate::random::{RandomSpec, RangeKind, random_case};
use crate::success_mdp::SuccessMdp;
use crate::targets::{psplus_n_step, psplus_target, td_n_step};

pub const RECURSION_5: Check = Check {
    name: "bellman_recursion_5",
    tolerance: 1e-9,
    unit: "absolute",
    measure: recursion_5,
};

pub const N_STEP_TARGETS: Check = Check {
    name: "n_step_targets",
    tolerance: 1e-9,
    unit: "absolute",
    measure: n_step_targets,
};

/// The exact `P^π(s⁺|·)` of the chain is a fixed point of (5): for every `(s, a)`,
/// `P^π(s⁺|s,a) = E_{s'}[y]` with `y` the target (6), and
/// `P^π(s⁺|s) = Σ_a π(a|s) P^π(s⁺|s,a)`; terminal states have `P = R₋/(R₋+R₊)`.
pub fn recursion_5(case: &Case) -> Measured {
    let (mdp, pi) = (&case.mdp, &case.policy);
    let (n, m, gamma, range) = (mdp.states(), mdp.actions(), mdp.gamma(), mdp.range());
    let exact = evaluate_success(&SuccessMdp::asymmetric(mdp), pi, Solver::Faer);
    let mut q_rhs = vec![0.0; n * m];
    for s in 0..n {
        for a in 0..m {
            q_rhs[s * m + a] = if mdp.is_terminal(s) {
                range.terminal_success()
            } else {
                mdp.next(s, a)
                    .iter()
                    .enumerate()
                    .map(|(t, &p)| {
                        p * psplus_target(
                            mdp.reward(s, a),
                            mdp.is_terminal(t),
                            exact.success[t],
                            gamma,
                            range,
                        )
                    })
                    .sum()
            };
        }
    }
    let v_rhs: Vec<f64> = (0..n)
        .map(|s| (0..m).map(|a| pi.prob(s, a) * q_rhs[s * m + a]).sum())
        .collect();
    let (dq, i) = max_abs_diff(&exact.q_success, &q_rhs);
    let (dv, s) = max_abs_diff(&exact.success, &v_rhs);
    Measured::worst([
        (
            dq,
            format!("P(s⁺|s,a) at state {}, action {}", i / m, i % m),
        ),
        (dv, format!("P(s⁺|s) at state {s}")),
    ])
}

/// Expected `n`-step target from `(s, a)` by exact enumeration of every segment of up to
/// `steps` transitions (following `π` after `a`), calling the target rule on each.
fn expected_n_step(
    mdp: &Mdp,
    pi: &Policy,
    start: (usize, usize),
    steps: usize,
    target: &dyn Fn(&[f64], bool, usize) -> f64,
) -> f64 {
    fn walk(
        mdp: &Mdp,
        pi: &Policy,
        s: usize,
        first_action: Option<usize>,
        left: usize,
        rewards: &mut Vec<f64>,
        target: &dyn Fn(&[f64], bool, usize) -> f64,
    ) -> f64 {
        if mdp.is_terminal(s) {
            return target(rewards, true, s);
        }
        if left == 0 {
            return target(rewards, false, s);
        }
        let mut total = 0.0;
        for a in 0..mdp.actions() {
            let w_a = match first_action {
                Some(first) => f64::from(u8::from(a == first)),
                None => pi.prob(s, a),
            };
            if w_a == 0.0 {
                continue;
            }
            rewards.push(mdp.reward(s, a));
            for (t, &p) in mdp.next(s, a).iter().enumerate() {
                if p > 0.0 {
                    total += w_a * p * walk(mdp, pi, t, None, left - 1, rewards, target);
                }
            }
            rewards.pop();
        }
        total
    }
    walk(
        mdp,
        pi,
        start.0,
        Some(start.1),
        steps,
        &mut Vec::new(),
        target,
    )
}

/// On a small random MDP drawn from the case's seed (at most 4 states, 3 actions, same
/// γ, terminals and range kind), the expectation of the `n`-step Ps⁺ target over all
/// segments equals `P^π(s⁺|s,a)`, and that of the `n`-step TD target equals `Q^π(s,a)`
/// (scaled to success units), for `n = 1, 2, 3`.
pub fn n_step_targets(case: &Case) -> Measured {
    let mut rng = case.rng();
    let spec = RandomSpec {
        states: case.mdp.states().min(4),
        actions: case.mdp.actions().min(3),
        gamma: case.mdp.gamma(),
        terminals: case.mdp.terminal().iter().any(|&t| t),
        range: if case.mdp.range().admits_terminals() {
            RangeKind::Loose
        } else {
            RangeKind::ExcludesZero
        },
    };
    let (mdp, pi) = random_case(spec, &mut rng);
    let (m, gamma, range) = (mdp.actions(), mdp.gamma(), mdp.range());
    let exact_p = evaluate_success(&SuccessMdp::asymmetric(&mdp), &pi, Solver::Faer);
    let exact_v = evaluate_value(&mdp, &pi, Solver::Faer);
    let slope = range.slope(gamma);
    let mut pairs = Vec::new();
    for steps in 1..=3 {
        for s in 0..mdp.states() {
            for a in 0..m {
                let ps = expected_n_step(&mdp, &pi, (s, a), steps, &|r, d, t| {
                    psplus_n_step(r, d, exact_p.success[t], gamma, range)
                });
                let td = expected_n_step(&mdp, &pi, (s, a), steps, &|r, d, t| {
                    td_n_step(r, d, exact_v.value[t], gamma)
                });
                let at = format!("n = {steps}, state {s}, action {a}");
                pairs.push((
                    (ps - exact_p.q_success[s * m + a]).abs(),
                    format!("Ps⁺ {at}"),
                ));
                pairs.push((
                    slope * (td - exact_v.q[s * m + a]).abs(),
                    format!("TD {at}"),
                ));
            }
        }
    }
    Measured::worst(pairs)
}
