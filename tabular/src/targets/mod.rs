//! The value-learning target rules, each defined once (scalar, f64).
//!
//! The tabular learners, the deep losses (as tensor forms tested against these), the
//! `successrl targets` command and the tests all use these definitions.
//!
//! Conventions shared by every rule: a transition (or `n`-step segment) gives rewards
//! `r_0..r_{j−1}` and a flag `terminal` saying whether the state reached after the last
//! reward is terminal; the next-state estimate is ignored when it is.

pub mod beta;
pub mod c51;
pub mod hl_gauss;
pub mod psplus;
pub mod readout;
pub mod td;

pub use beta::{BetaMoments, BetaTarget, beta_target};
pub use c51::{CategoricalSupport, c51_project, two_hot};
pub use hl_gauss::{BinSupport, hl_gauss_project};
pub use psplus::{psplus_n_step, psplus_target};
pub use td::{td_n_step, td_target};
