//! The reward bounds `[−R₋, R₊]` of Section 4.3 and the maps they define.
//!
//! Everything that turns a reward into a success probability, or a value into a
//! success probability and back, lives here, so the explicit success MDP, the
//! Bellman targets and the theorem checks share one definition.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A reward interval `[lo, hi]` with `lo = −R₋` and `hi = R₊` (Definition 4.3).
///
/// The paper assumes `R₋, R₊ ≥ 0`. Without terminal states the construction works for
/// any `lo < hi` (every termination-success probability `(r − lo)/(hi − lo)` is still in
/// `[0, 1]`); with terminal states `lo ≤ 0 ≤ hi` is required, because a terminal state
/// enters `s⁺` with probability `R₋/(R₋ + R₊) = −lo/(hi − lo)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardRange {
    pub lo: f64,
    pub hi: f64,
}

#[derive(Debug, Error, PartialEq)]
pub enum RangeError {
    #[error("reward_range [{lo}, {hi}] is not finite")]
    NotFinite { lo: f64, hi: f64 },
    #[error("reward_range [{lo}, {hi}] needs lo < hi (R₋ + R₊ > 0)")]
    Empty { lo: f64, hi: f64 },
    /// `R₋ + R₊` overflows f64: every success probability would be 0 (Definition 4.3).
    #[error("reward_range [{lo}, {hi}] is too wide: R₋ + R₊ = hi − lo overflows f64")]
    Overflow { lo: f64, hi: f64 },
}

impl RewardRange {
    /// A validated range.
    pub fn new(lo: f64, hi: f64) -> Result<Self, RangeError> {
        if !lo.is_finite() || !hi.is_finite() {
            return Err(RangeError::NotFinite { lo, hi });
        }
        if lo >= hi {
            return Err(RangeError::Empty { lo, hi });
        }
        if !(hi - lo).is_finite() {
            return Err(RangeError::Overflow { lo, hi });
        }
        Ok(Self { lo, hi })
    }

    /// The symmetric range `[−R, R]` of Definition 4.1.
    pub fn symmetric(r: f64) -> Result<Self, RangeError> {
        Self::new(-r, r)
    }

    /// `R₋ = −lo`.
    pub fn r_minus(&self) -> f64 {
        -self.lo
    }

    /// `R₊ = hi`.
    pub fn r_plus(&self) -> f64 {
        self.hi
    }

    /// Whether `r` lies in `[lo, hi]`.
    pub fn contains(&self, r: f64) -> bool {
        self.lo <= r && r <= self.hi
    }

    /// Whether a terminal state's success probability `R₋/(R₋+R₊)` is a probability.
    pub fn admits_terminals(&self) -> bool {
        self.contains(0.0)
    }

    /// Termination-success probability `(R₋ + r)/(R₋ + R₊)` (Definition 4.3; with
    /// `R₋ = R₊ = R` it is `1/2 + r/(2R)` of Definition 4.1).
    pub fn termination_success(&self, r: f64) -> f64 {
        (r - self.lo) / (self.hi - self.lo)
    }

    /// Success probability of a terminal state, `c = R₋/(R₋ + R₊)` (Definition 4.3).
    pub fn terminal_success(&self) -> f64 {
        self.termination_success(0.0)
    }

    /// Slope `(1 − γ)/(R₋ + R₊)` of the affine map of Theorem 4.4.
    pub fn slope(&self, gamma: f64) -> f64 {
        (1.0 - gamma) / (self.hi - self.lo)
    }

    /// Theorem 4.4: `P^π(s⁺|s) = R₋/(R₋+R₊) + (1−γ)/(R₋+R₊) · V^π(s)`.
    pub fn value_to_success(&self, v: f64, gamma: f64) -> f64 {
        self.terminal_success() + self.slope(gamma) * v
    }

    /// The reward of `other` with the same termination-success probability as `r` has
    /// here: `other.lo + (r − lo)·(other.hi − other.lo)/(hi − lo)`, the positive affine map
    /// of this range onto `other`. A task posed in its own bounds keeps every
    /// `(R₋ + r)/(R₋ + R₊)` of Definition 4.3 when its rewards are carried into a shared
    /// range this way (terminal states only where both ranges give them the same `c`,
    /// [`RewardRange::terminal_success`]).
    pub fn map_into(&self, other: &RewardRange, r: f64) -> f64 {
        other.lo + (r - self.lo) * ((other.hi - other.lo) / (self.hi - self.lo))
    }

    /// Theorem 4.4 inverted: `V = ((R₋+R₊) P − R₋)/(1−γ)`.
    pub fn success_to_value(&self, p: f64, gamma: f64) -> f64 {
        (p - self.terminal_success()) / self.slope(gamma)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_range_recovers_definition_4_1() {
        let range = RewardRange::symmetric(2.0).unwrap();
        for r in [-2.0, -0.5, 0.0, 1.3, 2.0] {
            let def_4_1 = 0.5 + r / (2.0 * 2.0);
            assert!((range.termination_success(r) - def_4_1).abs() < 1e-15);
        }
        assert_eq!(range.terminal_success(), 0.5);
    }

    #[test]
    fn affine_map_round_trips() {
        let range = RewardRange::new(-0.3, 4.0).unwrap();
        for v in [-30.0, 0.0, 12.5, 400.0] {
            let p = range.value_to_success(v, 0.99);
            assert!((range.success_to_value(p, 0.99) - v).abs() < 1e-9);
        }
    }

    #[test]
    fn map_into_keeps_the_termination_success() {
        let own = RewardRange::new(-0.162, 0.0).unwrap();
        let shared = RewardRange::new(-1627.0, 3.5).unwrap();
        for r in [-0.162, -0.1, -0.01, 0.0] {
            let mapped = own.map_into(&shared, r);
            let (p, q) = (
                own.termination_success(r),
                shared.termination_success(mapped),
            );
            assert!((p - q).abs() < 1e-12, "r = {r}: {p} vs {q}");
        }
        assert!((own.map_into(&shared, own.lo) - shared.lo).abs() < 1e-12);
        assert!((own.map_into(&shared, own.hi) - shared.hi).abs() < 1e-9);
    }

    #[test]
    fn invalid_ranges_are_rejected() {
        assert_eq!(
            RewardRange::new(1.0, 1.0),
            Err(RangeError::Empty { lo: 1.0, hi: 1.0 })
        );
        assert!(RewardRange::new(f64::NAN, 1.0).is_err());
        assert!(!RewardRange::new(0.5, 1.0).unwrap().admits_terminals());
    }
}
