//! The success MDP as an explicit `(n+2)`-state MDP (Definitions 4.1 and 4.3).
//!
//! States `0..n` are the original states, `n` is the success state `s⁺` and `n + 1` the
//! failure state `s⁻`; both are absorbing. The chain has no reward and no discount:
//! the quantity of interest is the probability of absorption in `s⁺`.

use crate::mdp::{Mdp, MdpError};
use crate::reward_range::RewardRange;

/// An explicit success MDP built from an original MDP and a reward range.
#[derive(Clone, Debug)]
pub struct SuccessMdp {
    n: usize,
    m: usize,
    /// `T(s'|s,a)` over the `n + 2` states, at `(s·m + a)·(n+2) + s'`.
    transitions: Vec<f64>,
    range: RewardRange,
}

impl SuccessMdp {
    /// Definition 4.3 with the MDP's own range `[−R₋, R₊]`.
    pub fn asymmetric(mdp: &Mdp) -> Self {
        let (n, m, gamma, range) = (mdp.states(), mdp.actions(), mdp.gamma(), mdp.range());
        let size = n + 2;
        let mut transitions = vec![0.0; size * m * size];
        let (success, failure) = (n, n + 1);
        for s in 0..size {
            for a in 0..m {
                let row = &mut transitions[(s * m + a) * size..(s * m + a + 1) * size];
                if s == success || s == failure {
                    row[s] = 1.0;
                } else if mdp.is_terminal(s) {
                    // "Upon reaching any terminal state, transition immediately to s⁺
                    // with probability R₋/(R₋+R₊) and to s⁻ otherwise."
                    row[success] = range.terminal_success();
                    row[failure] = 1.0 - range.terminal_success();
                } else {
                    // Continuation path with probability γ, termination path 1 − γ.
                    for (t, &p) in row.iter_mut().zip(mdp.next(s, a)) {
                        *t = gamma * p;
                    }
                    let win = range.termination_success(mdp.reward(s, a));
                    row[success] = (1.0 - gamma) * win;
                    row[failure] = (1.0 - gamma) * (1.0 - win);
                }
            }
        }
        Self {
            n,
            m,
            transitions,
            range,
        }
    }

    /// Definition 4.1: the symmetric construction with bound `R` (`|r| ≤ R`).
    pub fn symmetric(mdp: &Mdp, r_bound: f64) -> Result<Self, MdpError> {
        let range = RewardRange::symmetric(r_bound).map_err(MdpError::Range)?;
        Ok(Self::asymmetric(&mdp.with_range(range)?))
    }

    /// Number of original states `n` (the chain has `n + 2`).
    pub fn original_states(&self) -> usize {
        self.n
    }
    pub fn actions(&self) -> usize {
        self.m
    }
    /// Index of `s⁺`.
    pub fn success(&self) -> usize {
        self.n
    }
    /// Index of `s⁻`.
    pub fn failure(&self) -> usize {
        self.n + 1
    }
    /// The range the construction used.
    pub fn range(&self) -> RewardRange {
        self.range
    }
    /// The row `T(·|s, a)` over all `n + 2` states.
    pub fn next(&self, s: usize, a: usize) -> &[f64] {
        let size = self.n + 2;
        let start = (s * self.m + a) * size;
        &self.transitions[start..start + size]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_distributions_and_absorbing_states_absorb() {
        let mdp = Mdp::new(
            0.9,
            &[vec![1.0, -1.0], vec![0.0, 0.0]],
            &[
                vec![vec![0.5, 0.5], vec![1.0, 0.0]],
                vec![vec![0.0, 1.0], vec![0.0, 1.0]],
            ],
            Some(&[false, true]),
            Some((-2.0, 1.0)),
        )
        .unwrap();
        let chain = SuccessMdp::asymmetric(&mdp);
        for s in 0..4 {
            for a in 0..2 {
                let sum: f64 = chain.next(s, a).iter().sum();
                assert!((sum - 1.0).abs() < 1e-15);
            }
        }
        assert_eq!(chain.next(chain.success(), 0)[chain.success()], 1.0);
        assert_eq!(chain.next(chain.failure(), 1)[chain.failure()], 1.0);
        // Terminal state 1 resolves to s⁺ with R₋/(R₋+R₊) = 2/3.
        assert!((chain.next(1, 0)[chain.success()] - 2.0 / 3.0).abs() < 1e-15);
        // r = 1 = R₊ terminates into s⁺ with probability 1 − γ.
        assert!((chain.next(0, 0)[chain.success()] - 0.1).abs() < 1e-15);
    }

    #[test]
    fn symmetric_bound_must_cover_the_rewards() {
        let mdp = Mdp::new(0.5, &[vec![3.0]], &[vec![vec![1.0]]], None, None).unwrap();
        assert!(matches!(
            SuccessMdp::symmetric(&mdp, 2.0),
            Err(MdpError::RewardOutOfRange {
                state: 0,
                action: 0,
                ..
            })
        ));
        assert!(SuccessMdp::symmetric(&mdp, 3.0).is_ok());
    }
}
