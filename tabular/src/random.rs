//! Seeded random MDPs for the checks, the property tests and the benchmarks.

use crate::families::rows;
use crate::mdp::{Mdp, Policy};
use crate::reward_range::RewardRange;
use rand::Rng;

/// How the declared reward range relates to the rewards drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RangeKind {
    /// The default `[min(0, min r), max(0, max r)]`.
    Tight,
    /// Wider than the rewards on both sides (a loose bound, Section 4.3).
    Loose,
    /// A range that excludes 0 (all rewards of one sign); only without terminal states.
    ExcludesZero,
}

/// The knobs of one random MDP.
#[derive(Clone, Copy, Debug)]
pub struct RandomSpec {
    pub states: usize,
    pub actions: usize,
    pub gamma: f64,
    pub terminals: bool,
    pub range: RangeKind,
}

impl RandomSpec {
    /// A random spec with at most `max_states` states, `max_actions` actions and
    /// `γ ≤ gamma_max`, mixing every feature the checks must cover.
    pub fn sample(
        rng: &mut impl Rng,
        max_states: usize,
        max_actions: usize,
        gamma_max: f64,
    ) -> Self {
        let terminals = rng.random_bool(0.5);
        let range = match rng.random_range(0..3) {
            0 => RangeKind::Tight,
            1 => RangeKind::Loose,
            _ if terminals => RangeKind::Tight,
            _ => RangeKind::ExcludesZero,
        };
        // Half the draws are close to the upper limit, where the systems are stiffest.
        let gamma = if rng.random_bool(0.5) {
            gamma_max * rng.random::<f64>()
        } else {
            gamma_max * (1.0 - 0.05 * rng.random::<f64>())
        };
        Self {
            states: rng.random_range(1..=max_states),
            actions: rng.random_range(1..=max_actions),
            gamma,
            terminals,
            range,
        }
    }
}

/// Exponential weights normalised: a uniform draw from the simplex over `k` entries.
fn simplex(rng: &mut impl Rng, k: usize) -> Vec<f64> {
    let w: Vec<f64> = (0..k)
        .map(|_| -(1.0 - rng.random::<f64>()).ln() + 1e-12)
        .collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|x| x / total).collect()
}

/// A random MDP: each `(s, a)` reaches a random number of successors with random
/// weights; rewards uniform in a random interval; terminal states (if any) absorbing
/// with zero reward.
pub fn random_mdp(spec: RandomSpec, rng: &mut impl Rng) -> Mdp {
    let (n, m) = (spec.states, spec.actions);
    let terminal: Vec<bool> = (0..n)
        .map(|s| spec.terminals && s + 1 < n.max(2) && rng.random_bool(0.25))
        .collect();
    let (r_lo, r_hi) = match spec.range {
        RangeKind::ExcludesZero => {
            let lo = rng.random_range(0.1..3.0);
            let hi = lo + rng.random_range(0.1..3.0);
            if rng.random_bool(0.5) {
                (lo, hi)
            } else {
                (-hi, -lo)
            }
        }
        _ => (-rng.random_range(0.0..5.0), rng.random_range(0.01..5.0)),
    };
    let (rewards, transitions) = rows(n, m, &terminal, |_, _, row| {
        let reward = rng.random_range(r_lo..=r_hi);
        let branching = rng.random_range(1..=n);
        for w in simplex(rng, branching) {
            row[rng.random_range(0..n)] += w;
        }
        reward
    });
    let (lo, hi) = rewards
        .iter()
        .zip((0..n * m).map(|i| terminal[i / m]))
        .filter(|(_, t)| !*t)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), (&r, _)| {
            (l.min(r), h.max(r))
        });
    let range = match spec.range {
        RangeKind::Tight => RewardRange::new(lo.min(0.0), hi.max(0.0)),
        RangeKind::Loose => RewardRange::new(
            lo.min(0.0) - rng.random_range(0.0..2.0),
            hi.max(0.0) + rng.random_range(0.01..2.0),
        ),
        RangeKind::ExcludesZero if lo < hi => RewardRange::new(lo, hi),
        // A single non-terminal reward: widen so that lo < hi.
        RangeKind::ExcludesZero => RewardRange::new(lo - 0.05 * lo.abs(), hi + 0.05 * hi.abs()),
    }
    .or_else(|_| RewardRange::new(-1.0, 1.0))
    .expect("[-1, 1] is a valid range");
    Mdp::from_flat(spec.gamma, rewards, transitions, terminal, range)
        .expect("random MDPs are valid by construction")
}

/// A random policy: a uniform simplex draw per state, deterministic in a quarter of
/// the states and with some actions removed in another quarter.
pub fn random_policy(mdp: &Mdp, rng: &mut impl Rng) -> Policy {
    let m = mdp.actions();
    let mut probs = Vec::with_capacity(mdp.states() * m);
    for _ in 0..mdp.states() {
        let mut row = simplex(rng, m);
        match rng.random_range(0..4) {
            0 => {
                let a = rng.random_range(0..m);
                row = (0..m).map(|b| f64::from(u8::from(a == b))).collect();
            }
            1 if m > 1 => {
                row[rng.random_range(0..m)] = 0.0;
                let total: f64 = row.iter().sum();
                row.iter_mut().for_each(|x| *x /= total);
            }
            _ => {}
        }
        probs.extend(row);
    }
    Policy::from_flat(m, probs).expect("rows are distributions")
}

/// An MDP and policy drawn together from one spec.
pub fn random_case(spec: RandomSpec, rng: &mut impl Rng) -> (Mdp, Policy) {
    let mdp = random_mdp(spec, rng);
    let policy = random_policy(&mdp, rng);
    (mdp, policy)
}
