//! faer against nalgebra: two independent LU implementations give the same `V^π` and
//! `P^π(s⁺|·)`.

use super::{Case, Check, Measured, max_abs_diff};
use crate::evaluation::{evaluate_success, evaluate_value};
use crate::linalg::Solver;
use crate::success_mdp::SuccessMdp;

pub const CHECK: Check = Check {
    name: "faer_vs_nalgebra",
    tolerance: 1e-9,
    unit: "absolute",
    measure,
};

/// Largest difference between the solvers, in success-probability units (`V` is scaled
/// by the slope `(1−γ)/(R₋+R₊)` of Theorem 4.4).
pub fn measure(case: &Case) -> Measured {
    let (mdp, pi) = (&case.mdp, &case.policy);
    let slope = mdp.range().slope(mdp.gamma());
    let v_faer = evaluate_value(mdp, pi, Solver::Faer).value;
    let v_nalg = evaluate_value(mdp, pi, Solver::Nalgebra).value;
    let chain = SuccessMdp::asymmetric(mdp);
    let p_faer = evaluate_success(&chain, pi, Solver::Faer).success;
    let p_nalg = evaluate_success(&chain, pi, Solver::Nalgebra).success;
    let (dv, sv) = max_abs_diff(&v_faer, &v_nalg);
    let (dp, sp) = max_abs_diff(&p_faer, &p_nalg);
    Measured::worst([
        (slope * dv, format!("V at state {sv}")),
        (dp, format!("P(s⁺|s) at state {sp}")),
    ])
}
