//! Theorem 4.4: with asymmetric bounds (Definition 4.3),
//! `P^π(s⁺|s) = R₋/(R₋+R₊) + (1−γ)/(R₋+R₊) · V^π(s)`, also for action values.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::affine::THEOREM_4_4;
use successrl_tabular::evaluation::{evaluate_success, evaluate_value};
use successrl_tabular::linalg::Solver;
use successrl_tabular::{Mdp, Policy, SuccessMdp};

#[test]
fn holds_on_random_mdps() {
    assert_check(&THEOREM_4_4, &cases(44));
}

#[test]
fn two_state_example_by_hand() {
    // s0 --(r = 3)--> s1 (terminal); range [−1, 3]: c = 1/4, slope (1−γ)/4.
    let gamma = 0.5;
    let mdp = Mdp::new(
        gamma,
        &[vec![3.0], vec![0.0]],
        &[vec![vec![0.0, 1.0]], vec![vec![0.0, 1.0]]],
        Some(&[false, true]),
        Some((-1.0, 3.0)),
    )
    .unwrap();
    let pi = Policy::uniform(&mdp);
    let v = evaluate_value(&mdp, &pi, Solver::Faer).value;
    let p = evaluate_success(&SuccessMdp::asymmetric(&mdp), &pi, Solver::Faer).success;
    assert!((v[0] - 3.0).abs() < 1e-15 && v[1] == 0.0);
    // Direct: (1−γ)·(R₋+r)/(R₋+R₊) + γ·c = 0.5·1 + 0.5·0.25.
    assert!((p[0] - 0.625).abs() < 1e-15);
    assert!((p[0] - (0.25 + 0.5 / 4.0 * v[0])).abs() < 1e-15);
}
