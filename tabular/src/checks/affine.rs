//! Theorems 4.2 and 4.4: the success function of the explicit success MDP is the affine
//! image of the value function, `P^π(s⁺|s) = R₋/(R₋+R₊) + (1−γ)/(R₋+R₊) · V^π(s)`, for
//! state and action values alike.

use super::{Case, Check, Measured, max_abs_diff};
use crate::evaluation::{evaluate_success, evaluate_value};
use crate::linalg::Solver;
use crate::mdp::{Mdp, Policy};
use crate::reward_range::RewardRange;
use crate::success_mdp::SuccessMdp;

pub const THEOREM_4_2: Check = Check {
    name: "theorem_4_2",
    tolerance: 1e-9,
    unit: "absolute",
    measure: theorem_4_2,
};

pub const THEOREM_4_4: Check = Check {
    name: "theorem_4_4",
    tolerance: 1e-9,
    unit: "absolute",
    measure: theorem_4_4,
};

/// Exact `P^π` from the chain against `c + slope · V^π` (and `Q^π`), with `c` and the
/// slope from the range the chain was built with.
pub fn affine_error(mdp: &Mdp, chain: &SuccessMdp, policy: &Policy) -> Measured {
    let range: RewardRange = chain.range();
    let gamma = mdp.gamma();
    let values = evaluate_value(mdp, policy, Solver::Faer);
    let success = evaluate_success(chain, policy, Solver::Faer);
    let predict = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .map(|&x| range.value_to_success(x, gamma))
            .collect()
    };
    let (ds, s) = max_abs_diff(&success.success, &predict(&values.value));
    let (dq, i) = max_abs_diff(&success.q_success, &predict(&values.q));
    let m = mdp.actions();
    Measured::worst([
        (ds, format!("P(s⁺|s) at state {s}")),
        (
            dq,
            format!("P(s⁺|s,a) at state {}, action {}", i / m, i % m),
        ),
    ])
}

/// Theorem 4.2: the symmetric construction (Definition 4.1) with `R = max(|lo|, |hi|)`
/// of the case's range, `P = 1/2 + (1−γ)/(2R) V`.
pub fn theorem_4_2(case: &Case) -> Measured {
    let range = case.mdp.range();
    let r = range.lo.abs().max(range.hi.abs());
    let chain = SuccessMdp::symmetric(&case.mdp, r).expect("|r| ≤ R = max(|lo|, |hi|), R > 0");
    affine_error(&case.mdp, &chain, &case.policy)
}

/// Theorem 4.4: the asymmetric construction (Definition 4.3) with the case's range.
pub fn theorem_4_4(case: &Case) -> Measured {
    affine_error(&case.mdp, &SuccessMdp::asymmetric(&case.mdp), &case.policy)
}
