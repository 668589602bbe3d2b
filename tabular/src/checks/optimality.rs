//! Section 4.1/4.3 consequences: the optimal policies of the original and the success
//! MDP coincide, and with tight asymmetric bounds the success function spans `[0, 1]`.

use super::{Case, Check, Measured};
use crate::control::{optimal_success, optimal_value};
use crate::evaluation::{evaluate_success, evaluate_value};
use crate::linalg::Solver;
use crate::mdp::{Mdp, Policy};
use crate::success_mdp::SuccessMdp;

pub const OPTIMAL_POLICIES: Check = Check {
    name: "optimal_policies_coincide",
    tolerance: 1e-9,
    unit: "absolute",
    measure: optimal_policies,
};

pub const FULL_RANGE: Check = Check {
    name: "full_range_section_4_3",
    tolerance: 1e-9,
    unit: "absolute",
    measure: full_range,
};

/// Policy iteration in each MDP; the optimum of one is optimal in the other, and
/// `P* = c + slope · V*`. Errors in success units: `P* − P^{π*_V}`,
/// `slope·(V* − V^{π*_P})` and `|P* − (c + slope V*)|`, maximised over states.
pub fn optimal_policies(case: &Case) -> Measured {
    let mdp = &case.mdp;
    let (m, gamma, range) = (mdp.actions(), mdp.gamma(), mdp.range());
    let chain = SuccessMdp::asymmetric(mdp);
    let best_v = optimal_value(mdp);
    let best_p = optimal_success(&chain);
    let pi_v = Policy::deterministic(m, &best_v.actions);
    let pi_p = Policy::deterministic(m, &best_p.actions);
    let p_of_pi_v = evaluate_success(&chain, &pi_v, Solver::Faer).success;
    let v_of_pi_p = evaluate_value(mdp, &pi_p, Solver::Faer).value;
    let slope = range.slope(gamma);
    let mut pairs = Vec::new();
    for s in 0..mdp.states() {
        pairs.push((
            best_p.values[s] - p_of_pi_v[s],
            format!("π*_V suboptimal in the success MDP at state {s}"),
        ));
        pairs.push((
            slope * (best_v.values[s] - v_of_pi_p[s]),
            format!("π*_P suboptimal in the original MDP at state {s}"),
        ));
        pairs.push((
            (best_p.values[s] - range.value_to_success(best_v.values[s], gamma)).abs(),
            format!("P* vs affine V* at state {s}"),
        ));
    }
    Measured::worst(pairs)
}

/// Appends a best state (every action loops with reward `R₊`) and a worst state (loops
/// with `−R₋`) to the case's MDP: their values are the attainable extremes
/// `R₊/(1−γ)` and `−R₋/(1−γ)`, so Theorem 4.4 gives `P = 1` and `P = 0` exactly.
pub fn with_extreme_states(mdp: &Mdp) -> Mdp {
    let (n, m, range) = (mdp.states(), mdp.actions(), mdp.range());
    let mut rewards = mdp.rewards_nested();
    rewards.push(vec![range.hi; m]);
    rewards.push(vec![range.lo; m]);
    let mut transitions: Vec<Vec<Vec<f64>>> = mdp
        .transitions_nested()
        .into_iter()
        .map(|per_action| {
            per_action
                .into_iter()
                .map(|mut row| {
                    row.extend([0.0, 0.0]);
                    row
                })
                .collect()
        })
        .collect();
    for extreme in [n, n + 1] {
        let mut row = vec![0.0; n + 2];
        row[extreme] = 1.0;
        transitions.push(vec![row; m]);
    }
    let mut terminal = mdp.terminal().to_vec();
    terminal.extend([false, false]);
    Mdp::new(
        mdp.gamma(),
        &rewards,
        &transitions,
        Some(&terminal),
        Some((range.lo, range.hi)),
    )
    .expect("the extreme rewards lie on the range's bounds")
}

/// `|P(best) − 1|` and `|P(worst)|`; a violation if any success probability leaves
/// `[0, 1]` by more than the tolerance.
pub fn full_range(case: &Case) -> Measured {
    let mdp = with_extreme_states(&case.mdp);
    let n = case.mdp.states();
    let mut probs: Vec<Vec<f64>> = case.policy.nested();
    probs.extend(vec![vec![1.0 / mdp.actions() as f64; mdp.actions()]; 2]);
    let pi = Policy::new(&mdp, &probs).expect("rows are distributions");
    let p = evaluate_success(&SuccessMdp::asymmetric(&mdp), &pi, Solver::Faer).success;
    let mut out = Measured::worst([
        ((p[n] - 1.0).abs(), "best state: |P − 1|".to_string()),
        (p[n + 1].abs(), "worst state: |P − 0|".to_string()),
    ]);
    if let Some(s) = p.iter().position(|&x| !(-1e-9..=1.0 + 1e-9).contains(&x)) {
        out.violation = Some(format!("P(s⁺|{s}) = {} outside [0, 1]", p[s]));
    }
    out
}
