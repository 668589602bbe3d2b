//! Theorem 4.2: with the symmetric construction (Definition 4.1),
//! `P^π(s⁺|s) = (1−γ)/(2R) · V^π(s) + 1/2`.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::affine::{THEOREM_4_2, affine_error};
use successrl_tabular::evaluation::evaluate_success;
use successrl_tabular::linalg::Solver;
use successrl_tabular::{Mdp, Policy, SuccessMdp};

#[test]
fn holds_on_random_mdps() {
    assert_check(&THEOREM_4_2, &cases(42));
}

#[test]
fn one_state_loop_by_hand() {
    // One state looping with reward r: V = r/(1−γ), so P = 1/2 + r/(2R).
    let (r, gamma, bound) = (0.6, 0.8, 2.0);
    let mdp = Mdp::new(gamma, &[vec![r]], &[vec![vec![1.0]]], None, None).unwrap();
    let chain = SuccessMdp::symmetric(&mdp, bound).unwrap();
    let p = evaluate_success(&chain, &Policy::uniform(&mdp), Solver::Faer).success[0];
    assert!((p - (0.5 + r / (2.0 * bound))).abs() < 1e-15, "{p}");
}

#[test]
fn terminal_state_resolves_fifty_fifty() {
    let mdp = Mdp::new(
        0.9,
        &[vec![1.0], vec![0.0]],
        &[vec![vec![0.0, 1.0]], vec![vec![0.0, 1.0]]],
        Some(&[false, true]),
        None,
    )
    .unwrap();
    let chain = SuccessMdp::symmetric(&mdp, 1.0).unwrap();
    let p = evaluate_success(&chain, &Policy::uniform(&mdp), Solver::Faer).success;
    // s0: terminate w.p. 0.1 into s⁺ surely (r = R), else reach the terminal state (1/2).
    assert!((p[0] - (0.1 + 0.9 * 0.5)).abs() < 1e-15);
    assert_eq!(p[1], 0.5);
}

#[test]
fn the_check_detects_a_wrong_construction() {
    // Negative control: a chain built with another discount breaks the identity.
    let case = &cases(7)[3];
    let other = case.mdp.with_gamma(case.mdp.gamma() * 0.5).unwrap();
    let chain = SuccessMdp::asymmetric(&other);
    let m = affine_error(&case.mdp, &chain, &case.policy);
    assert!(m.error > 1e-3, "error {} should be large", m.error);
}
