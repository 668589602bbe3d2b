//! Monte Carlo simulation of the explicit success MDP and of the original MDP's
//! discounted return agree with the exact values within their confidence intervals.
//! False-failure rate: see `successrl_tabular::checks::monte_carlo` (≤ 1e-6 per
//! interval, ≤ 4.8e-4 for this test's 480 intervals; seeded, so deterministic).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::monte_carlo::CHECK;
use successrl_tabular::evaluation::evaluate_success;
use successrl_tabular::linalg::Solver;
use successrl_tabular::monte_carlo::{clopper_pearson, simulate_success};
use successrl_tabular::{Mdp, Policy, SuccessMdp};

#[test]
fn simulations_fall_inside_their_intervals() {
    assert_check(&CHECK, &cases(11));
}

#[test]
fn the_check_has_power_against_a_wrong_value() {
    // Negative control: one state looping with r = 0.5 in [−1, 1] has P = 0.75
    // (1/2 + r/(2R) at every step). 20 000 episodes at α = 1e-6 contain 0.75 and
    // exclude a value 0.03 away,.
    let mdp = Mdp::new(
        0.5,
        &[vec![0.5]],
        &[vec![vec![1.0]]],
        None,
        Some((-1.0, 1.0)),
    )
    .unwrap();
    let pi = Policy::uniform(&mdp);
    let chain = SuccessMdp::asymmetric(&mdp);
    let exact = evaluate_success(&chain, &pi, Solver::Faer).success[0];
    assert!((exact - 0.75).abs() < 1e-15);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let wins = simulate_success(&chain, &pi, 0, 20_000, &mut rng);
    let ci = clopper_pearson(wins, 20_000, 1e-6);
    assert!(ci.contains(0.75), "{ci:?}");
    assert!(!ci.contains(0.72) && !ci.contains(0.78), "{ci:?}");
}
