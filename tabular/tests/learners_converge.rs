//! Each learner converges to the exact fixed point on a small MDP (expected updates,
//! so without sampling noise), within the tolerance stated per rule; and sampled
//! learning gets close.

use successrl_tabular::Policy;
use successrl_tabular::families::{Family, RewardOptions};
use successrl_tabular::lab::{ActorKind, Mode, RunSpec, Sampling, run};
use successrl_tabular::learners::Approximation;
use successrl_tabular::learners::rule::Rule;
use successrl_tabular::targets::{BinSupport, CategoricalSupport};

fn spec(sampling: Sampling, steps: usize, lr: f64) -> RunSpec {
    RunSpec {
        mode: Mode::Evaluation,
        sampling,
        steps,
        checkpoints: 1,
        lr,
        target_period: 1,
        approximation: Approximation::Tabular,
        actor: ActorKind::Gradient,
        actor_lr: 0.0,
        entropy: 0.0,
    }
}

fn final_error(branching: usize, rule: Rule, sampling: Sampling, steps: usize, lr: f64) -> f64 {
    let family = Family::Garnet {
        states: 6,
        actions: 2,
        branching,
        terminal_states: 1,
    };
    let mdp = family.generate(0.8, RewardOptions::default(), 3).unwrap();
    let pi = Policy::uniform(&mdp);
    let out = run(&mdp, &pi, rule, &spec(sampling, steps, lr), 11);
    let e = out.last().unwrap().value_error;
    println!("{} branching {branching}: value RMSE {e:e}", rule.name());
    e
}

/// Values lie in [0, 1/(1−γ)] = [0, 5]: the supports cover every return.
fn atoms() -> CategoricalSupport {
    CategoricalSupport::new(0.0, 5.0, 51).unwrap()
}

#[test]
fn td_and_psplus_reach_the_exact_values() {
    assert!(final_error(2, Rule::Td, Sampling::Expected, 24_000, 0.5) < 1e-9);
    assert!(final_error(2, Rule::PsPlus, Sampling::Expected, 60_000, 8.0) < 1e-8);
    assert!(final_error(2, Rule::PsPlusLog, Sampling::Expected, 60_000, 8.0) < 1e-8);
}

#[test]
fn c51_and_two_hot_approach_the_exact_values() {
    // Both fixed points preserve the mean exactly (the supports cover every return),
    // but they put zero mass on some atoms, which a softmax reaches only in the limit:
    // measured 4.8e-3 (C51) and 5.0e-3 (two-hot) after 5000 sweeps; C51 keeps
    // improving like 1/t, two-hot plateaus (notebooks/03-hypotheses.md).
    assert!(
        final_error(
            2,
            Rule::C51 { support: atoms() },
            Sampling::Expected,
            60_000,
            2.0
        ) < 1e-2
    );
    assert!(
        final_error(
            2,
            Rule::TwoHot { support: atoms() },
            Sampling::Expected,
            60_000,
            2.0
        ) < 1e-2
    );
}

#[test]
fn hl_gauss_fixed_point_is_biased_by_at_most_a_bin() {
    let support = BinSupport::new(0.0, 5.0, 51).unwrap();
    let rule = Rule::HlGauss {
        support,
        sigma: support.sigma(0.75).unwrap(),
    };
    // Measured 1.0e-3 with 51 bins of width 0.1 on [0, 5].
    let e = final_error(2, rule, Sampling::Expected, 60_000, 2.0);
    assert!(e < support.width(), "{e}");
}

#[test]
fn beta_kl_mean_is_exact_on_a_deterministic_mdp() {
    // With one successor per (s, a) the KL fit can match each target exactly.
    assert!(
        final_error(
            1,
            Rule::BetaKl { nu_floor: 4.0 },
            Sampling::Expected,
            60_000,
            2.0
        ) < 1e-6
    );
}

/// Constant step sizes leave sampling noise: measured 0.024 (TD) and 0.043 (Ps⁺).
#[test]
fn sampled_td_and_psplus_get_close() {
    assert!(final_error(2, Rule::Td, Sampling::Generative, 200_000, 0.02) < 0.1);
    assert!(final_error(2, Rule::PsPlus, Sampling::Generative, 200_000, 0.4) < 0.1);
}
