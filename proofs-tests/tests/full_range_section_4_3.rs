//! Section 4.3: with `R₋, R₊` set from the most negative and most positive rewards, the
//! success function spans the full `[0, 1]`; a loose symmetric bound does not.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::optimality::{FULL_RANGE, with_extreme_states};
use successrl_tabular::evaluation::evaluate_success;
use successrl_tabular::linalg::Solver;
use successrl_tabular::{Mdp, Policy, SuccessMdp};

#[test]
fn extreme_values_map_to_zero_and_one() {
    assert_check(&FULL_RANGE, &cases(43));
}

#[test]
fn a_loose_symmetric_bound_confines_the_success_function() {
    // Rewards in [−1, 3]: the symmetric bound R = 3 maps the worst state to
    // 1/2 − 1/6 = 1/3, not 0; the asymmetric construction reaches 0.
    let base = Mdp::new(
        0.9,
        &[vec![0.0]],
        &[vec![vec![1.0]]],
        None,
        Some((-1.0, 3.0)),
    )
    .unwrap();
    let mdp = with_extreme_states(&base);
    let pi = Policy::uniform(&mdp);
    let sym = evaluate_success(
        &SuccessMdp::symmetric(&mdp, 3.0).unwrap(),
        &pi,
        Solver::Faer,
    )
    .success;
    let asym = evaluate_success(&SuccessMdp::asymmetric(&mdp), &pi, Solver::Faer).success;
    assert!((sym[2] - 1.0 / 3.0).abs() < 1e-12 && (sym[1] - 1.0).abs() < 1e-12);
    assert!(asym[2].abs() < 1e-12 && (asym[1] - 1.0).abs() < 1e-12);
}
