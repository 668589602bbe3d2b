//! The exact solvers: faer's LU agrees with nalgebra's on every random MDP.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::checks::solvers::CHECK;

#[test]
fn faer_and_nalgebra_agree() {
    assert_check(&CHECK, &cases(1));
}
