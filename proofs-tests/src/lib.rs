//! Shared helpers for the theorem tests in `tests/` (one file per claim of the paper).

use successrl_tabular::checks::{self, Case, Check};

/// Number of random MDPs each theorem test checks (the CLI's `verify` default is 200).
pub const CASES: usize = 120;

/// Random cases for a test, seeded by the test's own seed.
pub fn cases(seed: u64) -> Vec<Case> {
    checks::random_cases(CASES, seed)
}

/// Runs `check` on `cases` and panics with the worst location if it fails.
pub fn assert_check(check: &Check, cases: &[Case]) {
    let result = checks::run(check, cases);
    assert!(
        result.passed,
        "{} failed: max error {:e} > tolerance {:e}; worst: {}",
        result.name, result.max_error, result.tolerance, result.worst
    );
}

/// The notebooks in `notebooks/`, executed as doctests by `cargo test`.
pub mod notebooks {
    #[doc = include_str!("../../notebooks/01-success-mdp-by-hand.md")]
    pub mod success_mdp_by_hand {}
    #[doc = include_str!("../../notebooks/02-rules-compared.md")]
    pub mod rules_compared {}
    #[doc = include_str!("../../notebooks/03-hypotheses.md")]
    pub mod hypotheses {}
    #[doc = include_str!("../../notebooks/04-beta-floors.md")]
    pub mod beta_floors {}
    #[doc = include_str!("../../notebooks/05-reward-scale-and-multitask.md")]
    pub mod reward_scale_and_multitask {}
}
