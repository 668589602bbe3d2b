//! Theorem 4.5: `J_s(μ) = E_μ[log P^π(s⁺|s,a)] − KL(μ‖π)` (Eq. 7) has the unique
//! maximiser `μ* = π·P/ΣπP` with `J_s(μ*) = log P^π(s⁺|s)`; with a KL temperature other
//! than 1 the maximiser moves away from the posterior.

use successrl_proofs_tests::{assert_check, cases};
use successrl_tabular::bayes::{maximise_numerically, objective, posterior};
use successrl_tabular::checks::bayes::{NUMERICAL_OPTIMISER, POSTERIOR, TEMPERATURE};

#[test]
fn posterior_beats_random_distributions_and_attains_log_success() {
    assert_check(&POSTERIOR, &cases(45));
}

#[test]
fn a_numerical_optimiser_finds_the_posterior() {
    assert_check(&NUMERICAL_OPTIMISER, &cases(46));
}

#[test]
fn temperature_other_than_one_changes_the_maximiser() {
    assert_check(&TEMPERATURE, &cases(47));
}

#[test]
fn tempered_maximiser_is_not_the_posterior_on_an_example() {
    let pi = [0.5, 0.5];
    let p = [0.8, 0.2];
    let mu_star = posterior(&pi, &p);
    assert!((mu_star[0] - 0.8).abs() < 1e-15);
    for t in [0.5, 2.0] {
        let mu_t = maximise_numerically(&pi, &p, t);
        // π P^{1/T}: T = 0.5 → 0.64/0.68, T = 2 → √0.8/(√0.8 + √0.2) = 2/3.
        let want = if t == 0.5 { 0.64 / 0.68 } else { 2.0 / 3.0 };
        assert!((mu_t[0] - want).abs() < 1e-8, "T = {t}: {mu_t:?}");
        assert!(objective(&mu_t, &pi, &p, t) > objective(&mu_star, &pi, &p, t));
    }
}
