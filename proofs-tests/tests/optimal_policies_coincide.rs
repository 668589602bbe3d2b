//! Section 4.1: the success MDP and the original MDP share their optimal policies.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::optimality::OPTIMAL_POLICIES;
use successrl_tabular::control::{optimal_success, optimal_value};
use successrl_tabular::{Mdp, SuccessMdp};

#[test]
fn policy_iteration_finds_the_same_optimum_in_both_mdps() {
    assert_check(&OPTIMAL_POLICIES, &cases(13));
}

#[test]
fn two_armed_example_by_hand() {
    // Action 0: r = 1 then stay; action 1: r = 0 then move to a state paying 2 forever.
    let mdp = Mdp::new(
        0.9,
        &[vec![1.0, 0.0], vec![2.0, 2.0]],
        &[
            vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            vec![vec![0.0, 1.0], vec![0.0, 1.0]],
        ],
        None,
        None,
    )
    .unwrap();
    let v = optimal_value(&mdp);
    let p = optimal_success(&SuccessMdp::asymmetric(&mdp));
    assert_eq!(v.actions[0], 1, "0.9·2/(1−0.9) = 18 > 1/(1−0.9) = 10");
    assert_eq!(p.actions, v.actions);
}
