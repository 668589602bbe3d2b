//! Sample-based value learning on tabular MDPs with every rule of the paper, against
//! exact ground truth.
//!
//! - [`rule`]: the value-learning rules (TD, Ps⁺, Ps⁺ (log), HL-Gauss, C51, two-hot,
//!   Ps⁺ β-KL): critic head, readouts, targets (from [`crate::targets`]) and losses
//!   (from [`crate::losses`]).
//! - [`approx`]: per-`(s, a)` tables, linear features and a small MLP.
//! - [`critic`]: one critic = rule + approximator (+ target copy), the update step.
//! - [`actor`]: the softmax actor for control and the Bayesian update of Section 4.4.

pub mod actor;
pub mod approx;
pub mod critic;
pub mod rule;

pub use approx::{Approximation, Approximator};
pub use critic::Critic;
pub use rule::Rule;
