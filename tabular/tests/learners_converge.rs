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

fn small_garnet() -> (successrl_tabular::Mdp, Policy) {
    let family = Family::Garnet {
        states: 8,
        actions: 3,
        branching: 2,
        terminal_states: 1,
    };
    let mdp = family.generate(0.8, RewardOptions::default(), 5).unwrap();
    let pi = Policy::uniform(&mdp);
    (mdp, pi)
}

/// Control: the gradient actors reach a near-optimal policy and the Bayesian update of
/// Theorem 4.5 an optimal one (regret = mean over states of V* − V^π).
#[test]
fn control_reaches_the_optimal_policy() {
    let (mdp, pi) = small_garnet();
    let regret = |rule: Rule, actor: ActorKind| {
        let spec = RunSpec {
            mode: Mode::Control,
            actor,
            actor_lr: 1.0,
            entropy: 1e-3,
            ..spec(Sampling::Expected, 24_000, 0.5)
        };
        let r = run(&mdp, &pi, rule, &spec, 2).pop().unwrap().regret;
        println!("{} {actor:?}: regret {r:e}", rule.name());
        r
    };
    assert!(regret(Rule::Td, ActorKind::Gradient) < 0.01);
    assert!(regret(Rule::PsPlusLog, ActorKind::Gradient) < 0.05);
    assert!(regret(Rule::PsPlus, ActorKind::Bayes) < 1e-9);
}

/// Function approximation: linear and MLP critics learn (TD's error falls to half
/// that of the untrained critic or less; Ps⁺, which starts at P = 1/2 and hence close,
/// ends within 1.5× of TD's error at the same approximation), and with as many random
/// features as state-action pairs the linear critic approaches the exact values.
#[test]
fn function_approximation_learns() {
    let (mdp, pi) = small_garnet();
    for approximation in [
        Approximation::Linear { features: 16 },
        Approximation::Mlp {
            features: 16,
            hidden: 16,
        },
    ] {
        // Step sizes per rule: Ps⁺ steps on a logit, whose value scale is (R₋+R₊)/(1−γ).
        let final_error = |rule: Rule, lr: f64, steps: usize| {
            let s = RunSpec {
                approximation,
                ..spec(Sampling::Generative, steps, lr)
            };
            run(&mdp, &pi, rule, &s, 3).pop().unwrap().value_error
        };
        let (td_first, td_last) = (
            final_error(Rule::Td, 0.05, 1),
            final_error(Rule::Td, 0.05, 40_000),
        );
        let ps_last = final_error(Rule::PsPlus, 1.0, 40_000);
        println!("{approximation:?}: TD {td_first:e} → {td_last:e}, Ps⁺ {ps_last:e}");
        assert!(
            td_last < 0.5 * td_first,
            "{approximation:?}: TD {td_first} → {td_last}"
        );
        assert!(
            ps_last < 1.5 * td_last,
            "{approximation:?}: Ps⁺ {ps_last} vs TD {td_last}"
        );
    }
    let full = RunSpec {
        approximation: Approximation::Linear { features: 24 },
        ..spec(Sampling::Expected, 240_000, 0.5)
    };
    let e = run(&mdp, &pi, Rule::Td, &full, 3)
        .pop()
        .unwrap()
        .value_error;
    // Measured 7.0e-4: exact representation, but random features are ill-conditioned,
    // so expected-update SGD converges slowly.
    assert!(e < 5e-3, "{e}");
}
