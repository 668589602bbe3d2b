//! The `n`-step Ps⁺ and TD targets are unbiased: over all segments of `n` transitions
//! their expectation is exactly `P^π(s⁺|s,a)` and `Q^π(s,a)`.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::bellman::N_STEP_TARGETS;
use successrl_tabular::targets::{psplus_n_step, td_n_step};

#[test]
fn n_step_targets_match_the_exact_n_step_identity() {
    assert_check(&N_STEP_TARGETS, &cases(9));
}

#[test]
fn a_segment_cut_by_a_terminal_bootstraps_from_r_minus_share() {
    let range = successrl_tabular::RewardRange::new(-2.0, 2.0).unwrap();
    let y = psplus_n_step(&[2.0, -2.0], true, 0.9, 0.5, range);
    // (1−γ)[1 + γ·0] + γ²·(1/2)
    assert!((y - (0.5 + 0.25 * 0.5)).abs() < 1e-15);
    assert_eq!(td_n_step(&[2.0, -2.0], true, 100.0, 0.5), 1.0);
}
