//! The classic pendulum swing-up (Gymnasium `Pendulum-v1`): dense reward
//! `−(θ² + 0.1 θ̇² + 0.001 u²)` with `θ` normalised to `[−π, π)`, torque `u ∈ [−2, 2]`,
//! `θ̇` clipped to `[−8, 8]`, `dt = 0.05`, `g = 10`, `m = l = 1`, 200-step episodes, no
//! terminal states. Initial state `θ ~ U(−π, π)`, `θ̇ ~ U(−1, 1)`.
//!
//! Variants ([`Variant`]) change the mass and length (Gymnasium's `m`, `l`: `θ̈ = 3g/(2l)
//! sin θ + 3u/(m l²)`) and scale the reward and its bounds, so that one task can be posed
//! at reward scales 10⁻² … 10² (the reward-scale experiment) and tasks of one multitask
//! set can differ in dynamics and in scale (Section 1: a bounded-target critic is
//! insensitive to the reward's scale).

use super::{EnvSpec, Environment, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use successrl_tabular::reward_range::RewardRange;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const EPISODE: usize = 200;

/// The most negative reward: `θ = π`, `|θ̇| = 8`, `|u| = 2`.
pub const WORST_REWARD: f64 =
    PI * PI + 0.1 * MAX_SPEED * MAX_SPEED + 0.001 * MAX_TORQUE * MAX_TORQUE;

/// A pendulum's parameters, from its name: `pendulum` (m = l = 1, rewards as Gymnasium's)
/// or `pendulum-` followed by `-`-separated `mM` (mass), `lL` (length) and `rS` (reward
/// scale: every reward and both bounds × S), e.g. `pendulum-r100`, `pendulum-m2-l0.5-r0.01`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variant {
    pub mass: f64,
    pub length: f64,
    pub reward_scale: f64,
}

impl Default for Variant {
    fn default() -> Self {
        Self {
            mass: 1.0,
            length: 1.0,
            reward_scale: 1.0,
        }
    }
}

impl Variant {
    /// `None` where `name` is no pendulum's; an error names the bad part.
    pub fn parse(name: &str) -> Option<Result<Self, String>> {
        if name == "pendulum" {
            return Some(Ok(Self::default()));
        }
        let rest = name.strip_prefix("pendulum-")?;
        Some(Self::parse_parts(name, rest))
    }

    fn parse_parts(name: &str, rest: &str) -> Result<Self, String> {
        let mut v = Self::default();
        let mut seen = String::new();
        for part in rest.split('-') {
            let bad = || {
                format!(
                    "environment `{name}`: `{part}` is not mM, lL or rS with a positive \
                     number (mass, length, reward scale; e.g. pendulum-m2-l0.5-r100)"
                )
            };
            let mut chars = part.chars();
            let key = chars.next().ok_or_else(bad)?;
            let value: f64 = chars.as_str().parse().map_err(|_| bad())?;
            if !(value.is_finite() && value > 0.0) {
                return Err(bad());
            }
            if seen.contains(key) {
                return Err(format!("environment `{name}`: `{key}` is given twice"));
            }
            seen.push(key);
            match key {
                'm' => v.mass = value,
                'l' => v.length = value,
                'r' => v.reward_scale = value,
                _ => return Err(bad()),
            }
        }
        Ok(v)
    }
}

pub struct Pendulum {
    spec: EnvSpec,
    variant: Variant,
    theta: f64,
    theta_dot: f64,
    t: usize,
    /// The outcome of a sent step, until it is received.
    pending: Option<Step>,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    /// Gymnasium's `Pendulum-v1`.
    pub fn new() -> Self {
        Self::variant("pendulum", Variant::default())
    }

    /// The pendulum `variant`, named `name`.
    pub fn variant(name: &str, variant: Variant) -> Self {
        Self {
            spec: EnvSpec {
                name: name.into(),
                obs_dim: 3,
                action_dim: 1,
                reward_range: RewardRange::new(-WORST_REWARD * variant.reward_scale, 0.0)
                    .expect("a non-empty reward range"),
                max_episode_steps: EPISODE,
                reports_success: false,
            },
            variant,
            theta: 0.0,
            theta_dot: 0.0,
            t: 0,
            pending: None,
        }
    }

    /// One step of the Gymnasium dynamics.
    fn advance(&mut self, action: &[f32]) -> Step {
        let u = (action[0] as f64 * MAX_TORQUE).clamp(-MAX_TORQUE, MAX_TORQUE);
        let th = angle_normalize(self.theta);
        let cost = th * th + 0.1 * self.theta_dot * self.theta_dot + 0.001 * u * u;
        let (m, l) = (self.variant.mass, self.variant.length);
        let theta_dot = (self.theta_dot
            + (3.0 * G / (2.0 * l) * self.theta.sin() + 3.0 / (m * l * l) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta += theta_dot * DT;
        self.theta_dot = theta_dot;
        self.t += 1;
        Step {
            obs: self.obs(),
            reward: -cost * self.variant.reward_scale,
            terminated: false,
            truncated: self.t >= EPISODE,
            success: false,
        }
    }

    fn obs(&self) -> Vec<f32> {
        vec![
            self.theta.cos() as f32,
            self.theta.sin() as f32,
            self.theta_dot as f32,
        ]
    }
}

fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Environment for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, String> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.theta = rng.random_range(-PI..PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
        self.t = 0;
        Ok(self.obs())
    }

    fn send(&mut self, action: &[f32]) -> Result<(), String> {
        self.pending = Some(self.advance(action));
        Ok(())
    }

    fn receive(&mut self) -> Result<Step, String> {
        self.pending
            .take()
            .ok_or_else(|| "pendulum: receive without a sent action".to_string())
    }

    fn snapshot(&self) -> Option<Vec<f64>> {
        Some(vec![self.theta, self.theta_dot, self.t as f64])
    }

    fn restore(&mut self, state: &[f64]) -> Result<(), String> {
        match state {
            [theta, theta_dot, t] if t.fract() == 0.0 && *t >= 0.0 => {
                (self.theta, self.theta_dot, self.t) = (*theta, *theta_dot, *t as usize);
                Ok(())
            }
            _ => Err(format!("pendulum state must be [θ, θ̇, t], got {state:?}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_follows_the_gymnasium_dynamics() {
        let mut env = Pendulum::new();
        env.restore(&[1.0, 0.0, 0.0]).unwrap();
        let s = env.step(&[0.5]).unwrap(); // u = 1
        let theta_dot = (3.0 * G / 2.0 * 1f64.sin() + 3.0) * DT;
        assert!((env.theta_dot - theta_dot).abs() < 1e-15);
        assert!((env.theta - (1.0 + theta_dot * DT)).abs() < 1e-15);
        assert!((s.reward - -(1.0 + 0.001)).abs() < 1e-15);
        assert!(!s.terminated && !s.truncated);
    }

    #[test]
    fn a_variant_scales_rewards_and_bounds_and_changes_the_dynamics() {
        let v = Variant::parse("pendulum-m2-l0.5-r100").unwrap().unwrap();
        assert_eq!((v.mass, v.length, v.reward_scale), (2.0, 0.5, 100.0));
        let mut env = Pendulum::variant("pendulum-m2-l0.5-r100", v);
        let range = env.spec().reward_range;
        assert_eq!((range.lo, range.hi), (-100.0 * WORST_REWARD, 0.0));
        env.restore(&[1.0, 0.0, 0.0]).unwrap();
        let s = env.step(&[0.5]).unwrap(); // u = 1
        let theta_dot = (3.0 * G / (2.0 * 0.5) * 1f64.sin() + 3.0 / (2.0 * 0.25)) * DT;
        assert!((env.theta_dot - theta_dot).abs() < 1e-15);
        assert!((s.reward - -100.0 * (1.0 + 0.001)).abs() < 1e-12);
        // The same task at scale 1: the same trajectory, rewards ÷ 100.
        let mut base = Pendulum::new();
        let mut scaled = Pendulum::variant(
            "pendulum-r100",
            Variant::parse("pendulum-r100").unwrap().unwrap(),
        );
        base.reset(7).unwrap();
        scaled.reset(7).unwrap();
        for _ in 0..50 {
            let (a, b) = (base.step(&[0.3]).unwrap(), scaled.step(&[0.3]).unwrap());
            assert_eq!(a.obs, b.obs);
            assert!((b.reward - 100.0 * a.reward).abs() <= 1e-12 * b.reward.abs().max(1.0));
        }
        assert_eq!(Variant::parse("pendulum"), Some(Ok(Variant::default())));
        assert_eq!(Variant::parse("cartpole"), None);
        for bad in [
            "pendulum-",
            "pendulum-x2",
            "pendulum-m0",
            "pendulum-r-1",
            "pendulum-mnan",
            "pendulum-m2-m3",
            "pendulum-rinf",
        ] {
            let e = Variant::parse(bad).unwrap().unwrap_err();
            assert!(e.contains(bad) && !e.contains('\n'), "{bad}: {e}");
        }
    }

    #[test]
    fn upright_rest_is_an_equilibrium_with_reward_zero() {
        let mut env = Pendulum::new();
        env.restore(&[0.0, 0.0, 0.0]).unwrap();
        for _ in 0..10 {
            assert_eq!(env.step(&[0.0]).unwrap().reward, 0.0);
        }
    }

    #[test]
    fn rewards_stay_in_the_declared_range_and_episodes_truncate_at_200() {
        let mut env = Pendulum::new();
        let range = env.spec().reward_range;
        env.reset(3).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for t in 1..=EPISODE {
            let s = env.step(&[rng.random_range(-1.5..1.5)]).unwrap(); // actions past ±1 clip
            assert!(s.reward >= range.lo && s.reward <= range.hi, "{}", s.reward);
            assert_eq!(s.truncated, t == EPISODE);
        }
        assert!(env.restore(&[0.0, 1.0]).unwrap_err().contains("[θ, θ̇, t]"));
    }
}
