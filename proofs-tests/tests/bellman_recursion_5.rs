//! The Bellman recursion (5): the exact success function is a fixed point of the
//! target (6) in expectation.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::bellman::RECURSION_5;
use successrl_tabular::evaluation::evaluate_success;
use successrl_tabular::linalg::Solver;
use successrl_tabular::targets::psplus_target;
use successrl_tabular::{Policy, SuccessMdp};

#[test]
fn exact_success_function_is_a_fixed_point() {
    assert_check(&RECURSION_5, &cases(5));
}

#[test]
fn iterating_the_recursion_converges_to_the_exact_solution() {
    // Value iteration with the sampled-target rule in expectation (γ-contraction).
    let case = cases(55)
        .into_iter()
        .find(|c| c.mdp.gamma() < 0.95)
        .unwrap();
    let (mdp, pi): (_, &Policy) = (&case.mdp, &case.policy);
    let (n, m, gamma, range) = (mdp.states(), mdp.actions(), mdp.gamma(), mdp.range());
    let exact = evaluate_success(&SuccessMdp::asymmetric(mdp), pi, Solver::Faer).success;
    let mut p = vec![0.5; n];
    for _ in 0..2000 {
        p = (0..n)
            .map(|s| {
                if mdp.is_terminal(s) {
                    return range.terminal_success();
                }
                (0..m)
                    .map(|a| {
                        let next: f64 = mdp
                            .next(s, a)
                            .iter()
                            .enumerate()
                            .map(|(t, &q)| {
                                q * psplus_target(
                                    mdp.reward(s, a),
                                    mdp.is_terminal(t),
                                    p[t],
                                    gamma,
                                    range,
                                )
                            })
                            .sum();
                        pi.prob(s, a) * next
                    })
                    .sum()
            })
            .collect();
    }
    for (a, b) in p.iter().zip(&exact) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
}
