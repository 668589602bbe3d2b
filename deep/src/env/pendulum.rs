//! The classic pendulum swing-up (Gymnasium `Pendulum-v1`): dense reward
//! `−(θ² + 0.1 θ̇² + 0.001 u²)` with `θ` normalised to `[−π, π)`, torque `u ∈ [−2, 2]`,
//! `θ̇` clipped to `[−8, 8]`, `dt = 0.05`, `g = 10`, `m = l = 1`, 200-step episodes, no
//! terminal states. Initial state `θ ~ U(−π, π)`, `θ̇ ~ U(−1, 1)`.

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

pub struct Pendulum {
    spec: EnvSpec,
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
    pub fn new() -> Self {
        Self {
            spec: EnvSpec {
                name: "pendulum".into(),
                obs_dim: 3,
                action_dim: 1,
                reward_range: RewardRange::new(-WORST_REWARD, 0.0)
                    .expect("a non-empty reward range"),
                max_episode_steps: EPISODE,
                reports_success: false,
            },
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
        let theta_dot = (self.theta_dot + (3.0 * G / 2.0 * self.theta.sin() + 3.0 * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta += theta_dot * DT;
        self.theta_dot = theta_dot;
        self.t += 1;
        Step {
            obs: self.obs(),
            reward: -cost,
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
