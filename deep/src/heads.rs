//! Each value-learning rule as a batched critic head: what a critic member's raw outputs
//! `[B, K]` mean (readouts), the next-state quantity the ensemble averages, the target
//! (from [`crate::targets`], the tensor forms of the shared rules) and the per-row loss
//! (from [`crate::losses`]). The rule itself, its name and supports are
//! [`successrl_tabular::learners::rule::Rule`]: one definition for the tabular and the
//! deep learners.

use crate::config::Aggregation;
use crate::losses::{bce_with_logit, beta_kl, cross_entropy_logits, mse};
use crate::targets::{
    beta_target, c51_n_step, hl_gauss_project, psplus_n_step, td_n_step, two_hot,
};
use burn::tensor::Tensor;
use burn::tensor::activation::{log_sigmoid, sigmoid, softmax, softplus};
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
            Rule::PsPlus | Rule::PsPlusLog => sigmoid(column(out)),
            Rule::BetaKl { .. } => {
                let (a, b) = beta_params(out);
                a.clone() / (a + b)
            }
            _ => affine(self.value(out), |v| {
                self.ctx.range.value_to_success(v, self.ctx.gamma)
            }),
        }
    }

    /// `V̂(s, a)` per row (Theorem 4.4 inverted for the success critics).
    pub fn value(&self, out: Tensor<2>) -> Tensor<1> {
        match self.rule {
            Rule::Td => column(out),
            Rule::PsPlus | Rule::PsPlusLog | Rule::BetaKl { .. } => {
                affine(self.success(out), |p| {
                    self.ctx.range.success_to_value(p, self.ctx.gamma)
                })
            }
            Rule::HlGauss { support, .. } => {
                expectation(out, (0..support.bins).map(|k| support.centre(k)))
            }
            Rule::C51 { support } | Rule::TwoHot { support } => {
                expectation(out, (0..support.atoms).map(|k| support.atom(k)))
            }
        }
    }

    /// What the actor ascends (Appendix A.2): `σ(z)` (Ps⁺), `log σ(z)` (Ps⁺ (log)), the
    /// Beta mean (β-KL), the value (TD and the categorical rules).
    pub fn actor_readout(&self, out: Tensor<2>) -> Tensor<1> {
        match self.rule {
            Rule::PsPlus | Rule::BetaKl { .. } => self.success(out),
            Rule::PsPlusLog => log_sigmoid(column(out)),
            _ => self.value(out),
        }
    }

    /// One member's next-state quantity from its outputs at `(s', a')`.
    pub fn next(&self, out: Tensor<2>) -> Next {
        match self.rule {
            // Two-hot bootstraps from the expected value, as HL-Gauss: it encodes a
            // scalar TD target (the lossless-binning control of Section 5.4).
            Rule::Td | Rule::HlGauss { .. } | Rule::TwoHot { .. } => Next::Scalar(self.value(out)),
            Rule::PsPlus | Rule::PsPlusLog => Next::Scalar(self.success(out)),
            Rule::C51 { .. } => Next::Probs(softmax(out, 1)),
            Rule::BetaKl { .. } => {
                let (a, b) = beta_params(out);
                let total = a.clone() + b.clone();
                let mean = a.clone() / total.clone();
                let var = a * b / (total.clone().square() * total.add_scalar(1.0));
                Next::Moments {
                    second: var + mean.clone().square(),
                    mean,
                }
            }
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
        let (rewards, mask, terminal) =
            (seg.rewards.clone(), seg.mask.clone(), seg.terminal.clone());
        match (self.rule, next) {
            (Rule::Td, Next::Scalar(v)) => {
                Target::Scalar(td_n_step(rewards, mask, terminal, v, gamma))
            }
            (Rule::PsPlus | Rule::PsPlusLog, Next::Scalar(p)) => {
                Target::Scalar(psplus_n_step(rewards, mask, terminal, p, gamma, range))
            }
            (Rule::HlGauss { support, sigma }, Next::Scalar(v)) => Target::Probs(hl_gauss_project(
                td_n_step(rewards, mask, terminal, v, gamma),
                support,
                sigma,
            )),
            (Rule::TwoHot { support }, Next::Scalar(v)) => Target::Probs(two_hot(
                td_n_step(rewards, mask, terminal, v, gamma),
                support,
            )),
            (Rule::C51 { support }, Next::Probs(p)) => {
                Target::Probs(c51_n_step(rewards, mask, terminal, p, gamma, support))
            }
            (Rule::BetaKl { nu_floor }, Next::Moments { mean, second }) => {
                // Appendix A.4: β-KL targets are 1-step (checked when the agent is built).
                let reward = rewards.narrow(1, 0, 1).squeeze_dim::<1>(1);
                let var = (second - mean.clone().square()).clamp_min(0.0);
                let t = beta_target(reward, terminal, mean, var, gamma, range, nu_floor);
                Target::Beta {
                    at_floor: t.nu.lower_equal_elem(nu_floor).float(),
                    alpha: t.alpha,
                    beta: t.beta,
                }
            }
            _ => unreachable!("each rule aggregates its own kind of next quantity"),
        }
    }

    /// Per-row loss of raw outputs against a (constant) target.
    pub fn loss(&self, out: Tensor<2>, target: &Target) -> Tensor<1> {
        match (self.rule, target) {
            (Rule::Td, Target::Scalar(y)) => mse(column(out), y.clone().detach()),
            (Rule::PsPlus | Rule::PsPlusLog, Target::Scalar(y)) => {
                bce_with_logit(column(out), y.clone().detach())
            }
            (_, Target::Probs(t)) => cross_entropy_logits(out, t.clone().detach()),
            (Rule::BetaKl { .. }, Target::Beta { alpha, beta, .. }) => {
                let (a, b) = beta_params(out);
                // As the scalar rule: a target with m* ∈ {0, 1} has α* or β* = 0 where
                // the KL is undefined; clamp it like the online parameters.
                beta_kl(
                    alpha.clone().clamp_min(BETA_PARAM_MIN),
                    beta.clone().clamp_min(BETA_PARAM_MIN),
                    a,
                    b,
                )
            }
            _ => unreachable!("each rule builds its own kind of target"),
        }
    }
}

/// `(α, β) = max(softplus(x), 1e-3)` per channel (Appendix A.4).
pub fn beta_params(out: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
    let p = softplus(out, 1.0).clamp_min(BETA_PARAM_MIN);
    (
        p.clone().narrow(1, 0, 1).squeeze_dim::<1>(1),
        p.narrow(1, 1, 1).squeeze_dim::<1>(1),
    )
}

fn column(out: Tensor<2>) -> Tensor<1> {
    out.narrow(1, 0, 1).squeeze_dim::<1>(1)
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

/// Applies the affine scalar map `f` (one of the Theorem 4.4 maps) elementwise, so the
/// tensor form cannot drift from the scalar definition.
fn affine(x: Tensor<1>, f: impl Fn(f64) -> f64) -> Tensor<1> {
    let (at0, at1) = (f(0.0), f(1.0));
    x.mul_scalar(at1 - at0).add_scalar(at0)
}

/// `Σ_k softmax(z)_k c_k` per row.
fn expectation(logits: Tensor<2>, centres: impl Iterator<Item = f64>) -> Tensor<1> {
    let c = crate::constants::row(centres, &logits.device());
    let k = c.dims()[1];
    softmax(logits, 1)
        .matmul(c.reshape([k, 1]))
        .squeeze_dim::<1>(1)
}
