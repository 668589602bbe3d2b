//! Each value-learning rule as a batched critic head: what a critic member's raw outputs
//! `[B, K]` mean (readouts), the next-state quantity the ensemble averages, the target
//! (from [`crate::targets`], the tensor forms of the shared rules) and the per-row loss
//! (from [`crate::losses`]). The rule itself, its name and supports are
//! [`successrl_tabular::learners::rule::Rule`]: one definition for the tabular and the
//! deep learners.
//!
//! [`Head`] dispatches to one file per rule, as [`successrl_tabular::targets`] does:
//! `td.rs`, `psplus.rs` (Ps⁺ and Ps⁺ (log)), `hl_gauss.rs`, `c51.rs`, `two_hot.rs` and
//! `beta_kl.rs`, each holding the rule's readouts, next-state quantity, target and loss;
//! `readout.rs` holds the readouts they share.

mod beta_kl;
mod c51;
mod hl_gauss;
mod psplus;
mod readout;
mod td;
mod two_hot;

use crate::config::Aggregation;
use burn::tensor::Tensor;
pub use readout::beta_params;
pub use successrl_tabular::learners::rule::{BETA_PARAM_MIN, Ctx, Rule};

/// A batch of `n`-step segments (layout in [`crate::targets`]).
#[derive(Clone, Debug)]
pub struct Segments {
    /// `[B, n]` rewards.
    pub rewards: Tensor<2>,
    /// `[B, n]` prefix mask of the rewards inside each segment.
    pub mask: Tensor<2>,
    /// `[B]`: 1 where the state after the segment is terminal.
    pub terminal: Tensor<1>,
}

/// The next-state quantity a rule bootstraps from (per member, then combined over the
/// ensemble by [`Head::aggregate`]).
// Built and consumed once per update: boxing the larger variant buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Next {
    /// `V̄(s')` (TD, HL-Gauss, two-hot) or `P̄(s⁺|s')` (Ps⁺).
    Scalar(Tensor<1>),
    /// Atom probabilities `[B, K]` (C51).
    Probs(Tensor<2>),
    /// Beta moments `(μ', v')` (β-KL; a mixture's mean and variance average: the
    /// variance term is the members' mean variance plus the spread of their means).
    Moments { mean: Tensor<1>, second: Tensor<1> },
}

/// What a rule regresses to.
// Built and consumed once per update: boxing the larger variant buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Target {
    Scalar(Tensor<1>),
    Probs(Tensor<2>),
    /// `(α*, β*)`, and 1 where `ν*` sat at the floor (a diagnostic).
    Beta {
        alpha: Tensor<1>,
        beta: Tensor<1>,
        at_floor: Tensor<1>,
    },
}

/// A rule's head with the environment constants its readouts need.
#[derive(Clone, Copy, Debug)]
pub struct Head {
    pub rule: Rule,
    pub ctx: Ctx,
}

impl Head {
    /// A critic member's raw outputs whose prediction is `V = 0`, i.e. the success level
    /// `R₋/(R₋ + R₊)` (Theorem 4.4), where TD's critic starts: Ps⁺'s logit of it, clamped
    /// to `[1e-3, 1 − 1e-3]` (on a task with `R₊ = 0` it is 1), the binned rules'
    /// log-probabilities of 0's projection onto their support (floored at 1e-6), TD's 0.
    /// For `agent.critic_output_init = "value-zero"`.
    pub fn value_zero_outputs(&self) -> Result<Vec<f32>, String> {
        use successrl_tabular::targets::{hl_gauss_project, two_hot};
        let p = self.ctx.range.terminal_success().clamp(1e-3, 1.0 - 1e-3);
        let logs = |q: Vec<f64>| q.iter().map(|q| q.max(1e-6).ln() as f32).collect();
        Ok(match self.rule {
            Rule::Td => vec![0.0],
            Rule::PsPlus | Rule::PsPlusLog => vec![(p / (1.0 - p)).ln() as f32],
            Rule::HlGauss { support, sigma } => logs(hl_gauss_project(0.0, support, sigma)),
            Rule::C51 { support } | Rule::TwoHot { support } => logs(two_hot(0.0, support)),
            Rule::BetaKl { .. } => {
                return Err(
                    "agent.critic_output_init = \"value-zero\": the β-KL critic's \
                            two channels have no such start here; use \"default\""
                        .into(),
                );
            }
        })
    }

    /// Every rule has a deep head.
    pub fn new(rule: Rule, ctx: Ctx) -> Self {
        Self { rule, ctx }
    }

    /// Raw outputs per `(s, a)`.
    pub fn outputs(&self) -> usize {
        self.rule.outputs()
    }

    /// `P̂(s⁺|s, a)` per row.
    pub fn success(&self, out: Tensor<2>) -> Tensor<1> {
        match self.rule {
            Rule::Td => td::success(out, self.ctx),
            Rule::PsPlus | Rule::PsPlusLog => psplus::success(out),
            Rule::BetaKl { .. } => beta_kl::success(out),
            Rule::HlGauss { support, .. } => hl_gauss::success(out, support, self.ctx),
            Rule::C51 { support } => c51::success(out, support, self.ctx),
            Rule::TwoHot { support } => two_hot::success(out, support, self.ctx),
        }
    }

    /// `V̂(s, a)` per row (Theorem 4.4 inverted for the success critics).
    pub fn value(&self, out: Tensor<2>) -> Tensor<1> {
        match self.rule {
            Rule::Td => td::value(out),
            Rule::PsPlus | Rule::PsPlusLog => psplus::value(out, self.ctx),
            Rule::BetaKl { .. } => beta_kl::value(out, self.ctx),
            Rule::HlGauss { support, .. } => hl_gauss::value(out, support),
            Rule::C51 { support } => c51::value(out, support),
            Rule::TwoHot { support } => two_hot::value(out, support),
        }
    }

    /// What the actor ascends (Appendix A.2): `σ(z)` (Ps⁺), `log σ(z)` (Ps⁺ (log)), the
    /// Beta mean (β-KL), the value (TD and the categorical rules).
    pub fn actor_readout(&self, out: Tensor<2>) -> Tensor<1> {
        match self.rule {
            Rule::PsPlus => psplus::success(out),
            Rule::PsPlusLog => psplus::log_success(out),
            Rule::BetaKl { .. } => beta_kl::success(out),
            Rule::Td | Rule::HlGauss { .. } | Rule::C51 { .. } | Rule::TwoHot { .. } => {
                self.value(out)
            }
        }
    }

    /// One member's next-state quantity from its outputs at `(s', a')`.
    pub fn next(&self, out: Tensor<2>) -> Next {
        match self.rule {
            Rule::Td => td::next(out),
            Rule::PsPlus | Rule::PsPlusLog => psplus::next(out),
            Rule::HlGauss { support, .. } => hl_gauss::next(out, support),
            Rule::C51 { .. } => c51::next(out),
            Rule::TwoHot { support } => two_hot::next(out, support),
            Rule::BetaKl { .. } => beta_kl::next(out),
        }
    }

    /// The ensemble's next-state quantity from its members'. `Mean` for every rule
    /// (Appendix A.2: mean aggregation); `Min` (clipped double Q) for scalar quantities,
    /// which [`Head::check_aggregation`] has checked.
    pub fn aggregate(parts: Vec<Next>, how: Aggregation) -> Next {
        if how == Aggregation::Min {
            let scalars = parts.into_iter().map(|p| match p {
                Next::Scalar(v) => v,
                _ => unreachable!("min aggregation is checked to be over scalars"),
            });
            return Next::Scalar(combine(scalars, how));
        }
        let n = parts.len() as f64;
        let mut parts = parts.into_iter();
        let first = parts.next().expect("an ensemble has members");
        let sum = parts.fold(first, |acc, p| match (acc, p) {
            (Next::Scalar(a), Next::Scalar(b)) => Next::Scalar(a + b),
            (Next::Probs(a), Next::Probs(b)) => Next::Probs(a + b),
            (
                Next::Moments { mean, second },
                Next::Moments {
                    mean: m2,
                    second: s2,
                },
            ) => Next::Moments {
                mean: mean + m2,
                second: second + s2,
            },
            _ => unreachable!("one rule per ensemble"),
        });
        match sum {
            Next::Scalar(a) => Next::Scalar(a.div_scalar(n)),
            Next::Probs(a) => Next::Probs(a.div_scalar(n)),
            Next::Moments { mean, second } => Next::Moments {
                mean: mean.div_scalar(n),
                second: second.div_scalar(n),
            },
        }
    }

    /// `Ok` where this rule's next-state quantity can be combined `how`: the minimum of
    /// members needs a scalar one (a minimum of C51 distributions or Beta moments is not
    /// defined). The error names the key.
    pub fn check_aggregation(&self, how: Aggregation) -> Result<(), String> {
        match (how, self.rule) {
            (Aggregation::Min, Rule::C51 { .. } | Rule::BetaKl { .. }) => Err(format!(
                "agent.critic_aggregation = \"min\" needs a scalar next-state value \
                 (td, hl-gauss, two-hot, psplus, psplus-log), not `{}`",
                self.rule.name()
            )),
            _ => Ok(()),
        }
    }

    /// `Ok` where this rule's target is in return units, so that an entropy bonus
    /// `−α log π` can be added to its next-state value (SAC's soft target).
    pub fn check_entropy_bootstrap(&self) -> Result<(), String> {
        match self.rule {
            Rule::Td | Rule::HlGauss { .. } | Rule::TwoHot { .. } => Ok(()),
            _ => Err(format!(
                "agent.bootstrap_entropy = true needs a target in return units \
                 (td, hl-gauss, two-hot), not `{}`",
                self.rule.name()
            )),
        }
    }

    /// The rule's target for `segments` bootstrapping from the aggregated `next`.
    pub fn target(&self, seg: &Segments, next: Next) -> Target {
        let Ctx { gamma, range } = self.ctx;
        match (self.rule, next) {
            (Rule::Td, Next::Scalar(v)) => td::target(seg, v, gamma),
            (Rule::PsPlus | Rule::PsPlusLog, Next::Scalar(p)) => {
                psplus::target(seg, p, gamma, range)
            }
            (Rule::HlGauss { support, sigma }, Next::Scalar(v)) => {
                hl_gauss::target(seg, v, gamma, support, sigma)
            }
            (Rule::TwoHot { support }, Next::Scalar(v)) => two_hot::target(seg, v, gamma, support),
            (Rule::C51 { support }, Next::Probs(p)) => c51::target(seg, p, gamma, support),
            (Rule::BetaKl { nu_floor }, Next::Moments { mean, second }) => {
                beta_kl::target(seg, mean, second, gamma, range, nu_floor)
            }
            _ => unreachable!("each rule aggregates its own kind of next quantity"),
        }
    }

    /// Per-row loss of raw outputs against a (constant) target.
    pub fn loss(&self, out: Tensor<2>, target: &Target) -> Tensor<1> {
        match (self.rule, target) {
            (Rule::Td, Target::Scalar(y)) => td::loss(out, y),
            (Rule::PsPlus | Rule::PsPlusLog, Target::Scalar(y)) => psplus::loss(out, y),
            (Rule::HlGauss { .. }, Target::Probs(t)) => hl_gauss::loss(out, t),
            (Rule::C51 { .. }, Target::Probs(t)) => c51::loss(out, t),
            (Rule::TwoHot { .. }, Target::Probs(t)) => two_hot::loss(out, t),
            (Rule::BetaKl { .. }, Target::Beta { alpha, beta, .. }) => {
                beta_kl::loss(out, alpha, beta)
            }
            _ => unreachable!("each rule builds its own kind of target"),
        }
    }
}

/// Per-row mean or minimum of the members' scalars (target values or actor readouts).
pub fn combine(members: impl Iterator<Item = Tensor<1>>, how: Aggregation) -> Tensor<1> {
    let mut n = 0usize;
    let folded = members
        .inspect(|_| n += 1)
        .reduce(|a, b| match how {
            Aggregation::Mean => a + b,
            Aggregation::Min => a.min_pair(b),
        })
        .expect("an ensemble has members");
    match how {
        Aggregation::Mean => folded.div_scalar(n as f64),
        Aggregation::Min => folded,
    }
}
