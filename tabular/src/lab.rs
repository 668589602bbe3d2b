//! One tabular experiment: a rule learning on an MDP from samples, measured against the
//! exact solution at checkpoints. `successrl ablate` runs grids of these.

use crate::control::optimal_value;
use crate::evaluation::{evaluate_success, evaluate_value};
use crate::learners::actor::Actor;
use crate::learners::approx::Approximation;
use crate::learners::critic::{Branch, Critic};
use crate::learners::rule::{Ctx, Rule};
use crate::linalg::Solver;
use crate::mdp::{Mdp, Policy};
use crate::monte_carlo::sample_index;
use crate::success_mdp::SuccessMdp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Policy evaluation of a fixed policy, or control by an actor.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    Evaluation,
    Control,
}

/// Where transitions come from.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Sampling {
    /// `(s, a)` uniform, `s' ∼ P(·|s, a)` (a generative model).
    Generative,
    /// Trajectories of the uniform behaviour policy, restarting uniformly at terminal
    /// states and with probability 1% per step (off-policy data).
    Behaviour,
    /// Sweeps over every `(s, a)` with the target averaged exactly over `s'` (no
    /// sampling noise: converges to the rule's fixed point).
    Expected,
}

/// The actor used in control.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ActorKind {
    /// Gradient ascent on the critic's readout plus an entropy bonus (SAC-style).
    Gradient,
    /// The closed-form Bayesian update of Theorem 4.5 on `P̂(s⁺|s, ·)`.
    Bayes,
}

/// Everything about one run except the MDP, the rule and the seed. Every key has a
/// default ([`RunSpec::default`]), so a config names only what it changes.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RunSpec {
    pub mode: Mode,
    pub sampling: Sampling,
    /// Critic updates.
    pub steps: usize,
    /// Checkpoints, evenly spaced (the last at `steps`).
    pub checkpoints: usize,
    /// Critic step size.
    pub lr: f64,
    /// Copy the online critic into the target every this many updates (1: none).
    pub target_period: usize,
    pub approximation: Approximation,
    pub actor: ActorKind,
    pub actor_lr: f64,
    /// Entropy bonus weight `α` of the gradient actor.
    pub entropy: f64,
}

impl Default for RunSpec {
    fn default() -> Self {
        Self {
            mode: Mode::Evaluation,
            sampling: Sampling::Generative,
            steps: 100_000,
            checkpoints: 20,
            lr: 0.1,
            target_period: 1,
            approximation: Approximation::Tabular,
            actor: ActorKind::Gradient,
            actor_lr: 1.0,
            entropy: 0.0,
        }
    }
}

/// Metrics at one checkpoint.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Checkpoint {
    pub step: usize,
    /// RMSE of `V̂(s, a)` against the exact `Q^π(s, a)` over non-terminal states, in
    /// value units (success critics read out through Theorem 4.4).
    pub value_error: f64,
    /// Expected calibration error (10 equal bins) of `P̂(s⁺|s, a)` against the exact
    /// `P^π(s⁺|s, a)`.
    pub calibration_error: f64,
    /// Mean over states of `V*(s) − V^π'(s)`, `π'` the actor (control) or the greedy
    /// policy of the critic (evaluation).
    pub regret: f64,
    /// Mean training loss since the previous checkpoint.
    pub loss: f64,
    /// β-KL only: fraction of targets since the previous checkpoint whose concentration
    /// sat at `ν_floor` (NaN for other rules).
    pub floor_fraction: f64,
    pub wall_s: f64,
}

/// Expected calibration error with `bins` equal-width bins on the predictions.
pub fn expected_calibration_error(predicted: &[f64], truth: &[f64], bins: usize) -> f64 {
    let mut sums = vec![(0.0, 0.0); bins];
    for (&p, &t) in predicted.iter().zip(truth) {
        let b = ((p.clamp(0.0, 1.0) * bins as f64) as usize).min(bins - 1);
        sums[b].0 += p;
        sums[b].1 += t;
    }
    let n = predicted.len() as f64;
    // Σ_b (n_b/N)·|mean P̂_b − mean P_b| = Σ_b |Σ P̂_b − Σ P_b| / N.
    sums.iter().map(|&(p, t)| (p - t).abs() / n).sum()
}

/// Runs `rule` on `mdp` (evaluating `policy`, or controlling from the uniform policy),
/// returning one [`Checkpoint`] per checkpoint.
pub fn run(mdp: &Mdp, policy: &Policy, rule: Rule, spec: &RunSpec, seed: u64) -> Vec<Checkpoint> {
    let start = Instant::now();
    let (n, m) = (mdp.states(), mdp.actions());
    let ctx = Ctx {
        gamma: mdp.gamma(),
        range: mdp.range(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut critic = Critic::new(
        rule,
        ctx,
        spec.approximation,
        (n, m),
        spec.target_period,
        seed ^ 0x5eed,
    );
    let mut actor = Actor::uniform(n, m);
    let optimum = optimal_value(mdp);
    let chain = SuccessMdp::asymmetric(mdp);
    let every = (spec.steps / spec.checkpoints.max(1)).max(1);
    let (mut loss_sum, mut loss_count) = (0.0, 0usize);
    let mut state = rng.random_range(0..n);
    let mut sweep = 0usize;
    let mut out = Vec::new();
    for step in 1..=spec.steps {
        let (s, a) = match spec.sampling {
            Sampling::Generative => (rng.random_range(0..n), rng.random_range(0..m)),
            Sampling::Behaviour => {
                if mdp.is_terminal(state) || rng.random_bool(0.01) {
                    state = rng.random_range(0..n);
                }
                (state, rng.random_range(0..m))
            }
            Sampling::Expected => {
                sweep = (sweep + 1) % (n * m);
                (sweep / m, sweep % m)
            }
        };
        let next_policy = |t: usize| -> &[f64] {
            match spec.mode {
                Mode::Evaluation => policy.row(t),
                Mode::Control => actor.row(t),
            }
        };
        let loss = if spec.sampling == Sampling::Expected {
            let branches: Vec<Branch> = mdp
                .next(s, a)
                .iter()
                .enumerate()
                .filter(|(_, p)| **p > 0.0)
                .map(|(t, &p)| Branch {
                    weight: p,
                    next_state: t,
                    terminal: mdp.is_terminal(t),
                    next_policy: next_policy(t),
                })
                .collect();
            critic.update(s, a, mdp.reward(s, a), &branches, spec.lr)
        } else {
            let t = sample_index(mdp.next(s, a), &mut rng);
            if spec.sampling == Sampling::Behaviour {
                state = t;
            }
            let branch = Branch {
                weight: 1.0,
                next_state: t,
                terminal: mdp.is_terminal(t),
                next_policy: next_policy(t),
            };
            critic.update(s, a, mdp.reward(s, a), &[branch], spec.lr)
        };
        loss_sum += loss;
        loss_count += 1;
        if spec.mode == Mode::Control && !mdp.is_terminal(s) {
            match spec.actor {
                ActorKind::Gradient => {
                    let f: Vec<f64> = (0..m).map(|b| critic.actor_readout(s, b)).collect();
                    actor.ascend(s, &f, spec.actor_lr, spec.entropy);
                }
                ActorKind::Bayes => {
                    let p: Vec<f64> = (0..m).map(|b| critic.success(s, b)).collect();
                    actor.bayes(s, &p);
                }
            }
        }
        if step % every == 0 || step == spec.steps {
            let evaluated = match spec.mode {
                Mode::Evaluation => policy.clone(),
                Mode::Control => actor.policy(),
            };
            let q = evaluate_value(mdp, &evaluated, Solver::Faer).q;
            let p = evaluate_success(&chain, &evaluated, Solver::Faer).q_success;
            let live: Vec<usize> = (0..n * m).filter(|i| !mdp.is_terminal(i / m)).collect();
            let v_hat: Vec<f64> = live.iter().map(|&i| critic.value(i / m, i % m)).collect();
            let p_hat: Vec<f64> = live.iter().map(|&i| critic.success(i / m, i % m)).collect();
            let q_live: Vec<f64> = live.iter().map(|&i| q[i]).collect();
            let p_live: Vec<f64> = live.iter().map(|&i| p[i]).collect();
            let rmse = if live.is_empty() {
                0.0
            } else {
                (v_hat
                    .iter()
                    .zip(&q_live)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    / live.len() as f64)
                    .sqrt()
            };
            let acting = match spec.mode {
                Mode::Control => evaluated,
                Mode::Evaluation => {
                    let greedy: Vec<usize> = (0..n)
                        .map(|s| {
                            (0..m)
                                .max_by(|&x, &y| critic.value(s, x).total_cmp(&critic.value(s, y)))
                                .unwrap_or(0)
                        })
                        .collect();
                    Policy::deterministic(m, &greedy)
                }
            };
            let v_acting = evaluate_value(mdp, &acting, Solver::Faer).value;
            let regret = optimum
                .values
                .iter()
                .zip(&v_acting)
                .map(|(a, b)| a - b)
                .sum::<f64>()
                / n as f64;
            let floor_fraction = if matches!(rule, Rule::BetaKl { .. }) {
                critic.floor_hits as f64 / critic.targets_formed.max(1) as f64
            } else {
                f64::NAN
            };
            critic.floor_hits = 0;
            critic.targets_formed = 0;
            out.push(Checkpoint {
                step,
                value_error: rmse,
                calibration_error: if live.is_empty() {
                    0.0
                } else {
                    expected_calibration_error(&p_hat, &p_live, 10)
                },
                regret,
                loss: loss_sum / loss_count.max(1) as f64,
                floor_fraction,
                wall_s: start.elapsed().as_secs_f64(),
            });
            (loss_sum, loss_count) = (0.0, 0);
        }
    }
    out
}
