//! The value-learning rules as critic heads: how many raw outputs, how they read out as
//! a success probability or a value, which target they regress to, and the loss.

use crate::losses::{bce_with_logit, beta_kl, cross_entropy_logits, mse, softmax_into};
use crate::reward_range::RewardRange;
use crate::targets::readout::{log_sigmoid, sigmoid};
use crate::targets::{
    BetaMoments, BinSupport, CategoricalSupport, beta_target, c51_project, hl_gauss_project,
    psplus_target, td_target, two_hot,
};

/// Lower clamp on the online Beta parameters (Appendix A.4).
pub const BETA_PARAM_MIN: f64 = 1e-3;

/// A value-learning rule with its parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rule {
    /// Scalar critic, MSE on the TD target (Eq. 2).
    Td,
    /// Sigmoid critic, BCE on the target (6); the actor ascends `σ(z)`.
    PsPlus,
    /// As `PsPlus`, but the actor ascends `log σ(z)` (the Bayesian update, Section 4.4).
    PsPlusLog,
    /// Cross-entropy to the HL-Gauss projection of the TD target.
    HlGauss { support: BinSupport, sigma: f64 },
    /// Cross-entropy to the categorical projection of the next-state distribution.
    C51 { support: CategoricalSupport },
    /// Cross-entropy to the two-hot encoding of the TD target (lossless binning).
    TwoHot { support: CategoricalSupport },
    /// Two softplus channels `(α, β)`, forward KL to the moment-matched Beta target
    /// (Section 4.6) with concentration floor `nu_floor`.
    BetaKl { nu_floor: f64 },
}

/// The next-state quantity a rule bootstraps from, aggregated over next actions.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    /// `V̄(s')` (TD, HL-Gauss, two-hot) or `P̄(s⁺|s')` (Ps⁺).
    Scalar(f64),
    /// Next-state return distribution on the atoms (C51).
    Probs(Vec<f64>),
    /// Next-state success-probability moments (β-KL).
    Moments(BetaMoments),
}

/// What a rule regresses to for one transition.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    Scalar(f64),
    Probs(Vec<f64>),
    /// `(α*, β*)` and whether `ν*` sat at the floor.
    Beta {
        alpha: f64,
        beta: f64,
        at_floor: bool,
    },
}

/// The MDP constants the readouts need.
#[derive(Clone, Copy, Debug)]
pub struct Ctx {
    pub gamma: f64,
    pub range: RewardRange,
}

fn beta_params(out: &[f64]) -> (f64, f64) {
    let softplus = |x: f64| {
        if x > 0.0 {
            x + (-x).exp().ln_1p()
        } else {
            x.exp().ln_1p()
        }
    };
    (
        softplus(out[0]).max(BETA_PARAM_MIN),
        softplus(out[1]).max(BETA_PARAM_MIN),
    )
}

/// `Σ_k softmax(z)_k · value(k)` without allocating (the categorical readout).
fn softmax_mean(logits: &[f64], value: impl Fn(usize) -> f64) -> f64 {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (mut total, mut weighted) = (0.0, 0.0);
    for (k, &z) in logits.iter().enumerate() {
        let w = (z - max).exp();
        total += w;
        weighted += w * value(k);
    }
    weighted / total
}

impl Rule {
    /// The name used in configs, CSVs and plots.
    pub fn name(&self) -> &'static str {
        match self {
            Rule::Td => "td",
            Rule::PsPlus => "psplus",
            Rule::PsPlusLog => "psplus-log",
            Rule::HlGauss { .. } => "hl-gauss",
            Rule::C51 { .. } => "c51",
            Rule::TwoHot { .. } => "two-hot",
            Rule::BetaKl { .. } => "psplus-beta",
        }
    }

    /// Number of raw critic outputs per `(s, a)`.
    pub fn outputs(&self) -> usize {
        match self {
            Rule::Td | Rule::PsPlus | Rule::PsPlusLog => 1,
            Rule::HlGauss { support, .. } => support.bins,
            Rule::C51 { support } | Rule::TwoHot { support } => support.atoms,
            Rule::BetaKl { .. } => 2,
        }
    }

    /// The value `V̂(s, a)` read from raw outputs (Theorem 4.4 inverted for the
    /// success critics).
    pub fn value(&self, out: &[f64], ctx: Ctx) -> f64 {
        match self {
            Rule::Td => out[0],
            Rule::PsPlus | Rule::PsPlusLog | Rule::BetaKl { .. } => ctx
                .range
                .success_to_value(self.success(out, ctx), ctx.gamma),
            Rule::HlGauss { support, .. } => softmax_mean(out, |k| support.centre(k)),
            Rule::C51 { support } | Rule::TwoHot { support } => {
                softmax_mean(out, |k| support.atom(k))
            }
        }
    }

    /// The success probability `P̂(s⁺|s, a)` read from raw outputs (Theorem 4.4 for the
    /// value critics).
    pub fn success(&self, out: &[f64], ctx: Ctx) -> f64 {
        match self {
            Rule::PsPlus | Rule::PsPlusLog => sigmoid(out[0]),
            Rule::BetaKl { .. } => {
                let (a, b) = beta_params(out);
                a / (a + b)
            }
            _ => ctx.range.value_to_success(self.value(out, ctx), ctx.gamma),
        }
    }

    /// What the actor ascends: `σ(z)` (Ps⁺), `log σ(z)` (Ps⁺ (log)), the Beta mean
    /// (β-KL), the value (TD and the categorical rules).
    pub fn actor_readout(&self, out: &[f64], ctx: Ctx) -> f64 {
        match self {
            Rule::PsPlus | Rule::BetaKl { .. } => self.success(out, ctx),
            Rule::PsPlusLog => log_sigmoid(out[0]),
            _ => self.value(out, ctx),
        }
    }

    /// Aggregates next-action outputs `outs[a']` with weights `pi[a']`.
    pub fn next(&self, outs: &[f64], pi: &[f64], ctx: Ctx) -> Next {
        let k = self.outputs();
        let rows = outs.chunks(k).zip(pi).filter(|(_, w)| **w > 0.0);
        match self {
            Rule::Td => Next::Scalar(rows.map(|(o, w)| w * o[0]).sum()),
            Rule::PsPlus | Rule::PsPlusLog => {
                Next::Scalar(rows.map(|(o, w)| w * sigmoid(o[0])).sum())
            }
            Rule::HlGauss { .. } | Rule::TwoHot { .. } => {
                Next::Scalar(rows.map(|(o, w)| w * self.value(o, ctx)).sum())
            }
            Rule::C51 { .. } => {
                let mut mix = vec![0.0; k];
                let mut p = vec![0.0; k];
                for (o, w) in rows {
                    softmax_into(o, &mut p);
                    mix.iter_mut().zip(&p).for_each(|(m, x)| *m += w * x);
                }
                Next::Probs(mix)
            }
            Rule::BetaKl { .. } => Next::Moments(BetaMoments::mixture(rows.map(|(o, w)| {
                let (a, b) = beta_params(o);
                (*w, BetaMoments::of(a, b))
            }))),
        }
    }

    /// The target for a transition with reward `r` into a next state that is terminal
    /// or not, bootstrapping from `next` (ignored at a terminal next state).
    pub fn target(&self, reward: f64, terminal: bool, next: &Next, ctx: Ctx) -> Target {
        let scalar = |n: &Next| match n {
            Next::Scalar(x) => *x,
            _ => unreachable!("scalar rules aggregate scalars"),
        };
        match self {
            Rule::Td => Target::Scalar(td_target(reward, terminal, scalar(next), ctx.gamma)),
            Rule::PsPlus | Rule::PsPlusLog => Target::Scalar(psplus_target(
                reward,
                terminal,
                scalar(next),
                ctx.gamma,
                ctx.range,
            )),
            Rule::HlGauss { support, sigma } => Target::Probs(hl_gauss_project(
                td_target(reward, terminal, scalar(next), ctx.gamma),
                *support,
                *sigma,
            )),
            Rule::TwoHot { support } => Target::Probs(two_hot(
                td_target(reward, terminal, scalar(next), ctx.gamma),
                *support,
            )),
            Rule::C51 { support } => match next {
                Next::Probs(p) => {
                    Target::Probs(c51_project(&[reward], terminal, p, ctx.gamma, *support))
                }
                _ => unreachable!("C51 aggregates distributions"),
            },
            Rule::BetaKl { nu_floor } => match next {
                Next::Moments(m) => {
                    let t = beta_target(reward, terminal, *m, ctx.gamma, ctx.range, *nu_floor);
                    Target::Beta {
                        alpha: t.alpha,
                        beta: t.beta,
                        at_floor: t.nu <= *nu_floor,
                    }
                }
                _ => unreachable!("β-KL aggregates moments"),
            },
        }
    }

    /// Loss of raw outputs `out` against `target`, with its gradient (added, times
    /// `weight`, into `grad`).
    pub fn loss(&self, out: &[f64], target: &Target, weight: f64, grad: &mut [f64]) -> f64 {
        match (self, target) {
            (Rule::Td, Target::Scalar(y)) => {
                let (l, g) = mse(out[0], *y);
                grad[0] += weight * g;
                l
            }
            (Rule::PsPlus | Rule::PsPlusLog, Target::Scalar(y)) => {
                let (l, g) = bce_with_logit(out[0], *y);
                grad[0] += weight * g;
                l
            }
            (_, Target::Probs(t)) => {
                let mut g = vec![0.0; out.len()];
                let l = cross_entropy_logits(out, t, &mut g);
                grad.iter_mut().zip(&g).for_each(|(a, b)| *a += weight * b);
                l
            }
            (Rule::BetaKl { .. }, Target::Beta { alpha, beta, .. }) => {
                let (a, b) = beta_params(out);
                // A target with m* ∈ {0, 1} (e.g. a terminal next state with R₋ = 0 and
                // reward 0) has α* or β* = 0, where the KL is undefined: clamp the target
                // like the online parameters.
                let t = (alpha.max(BETA_PARAM_MIN), beta.max(BETA_PARAM_MIN));
                let (l, g) = beta_kl(t, (a, b));
                // Through softplus (derivative σ(x)); zero where the clamp is active.
                for (i, (x, p)) in out.iter().zip([a, b]).enumerate() {
                    if p > BETA_PARAM_MIN {
                        grad[i] += weight * g[i] * sigmoid(*x);
                    }
                }
                l
            }
            _ => unreachable!("each rule builds its own kind of target"),
        }
    }
}
