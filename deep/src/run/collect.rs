//! Acting in every task's simulator during a collecting phase: one step per task per
//! gradient step (the first `random_steps` of each task uniformly random, then the
//! stochastic actor), each transition into its task's replay with its reward checked
//! against the task's bounds (Definition 4.3 needs them) and carried through the set's
//! reward map ([`TaskSet::reward_map`]).

use super::dir::{Restored, files};
use super::state::{Episode, LoopState};
use crate::agent::Agent;
use crate::config::Config;
use crate::env::{self, EnvSpec, Environment};
use crate::replay::{Replay, Transition};
use crate::seeds::{episode_seed, task_seed};
use crate::task_set::TaskSet;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use successrl_tabular::reward_range::RewardRange;

/// Every task's simulator, replay and episode in progress.
pub(crate) struct Collector {
    envs: Vec<Box<dyn Environment>>,
    pub(crate) episodes: Vec<Episode>,
    /// Task `k`'s reward map into the set's range, if it has one.
    maps: Vec<Option<(RewardRange, RewardRange)>>,
    /// Task `k`'s episodes are seeded from `seeds[k]` ([`task_seed`]).
    seeds: Vec<u64>,
    specs: Vec<EnvSpec>,
    names: Vec<String>,
    /// The agent's padded widths.
    obs_width: usize,
    action_width: usize,
    random_steps: usize,
    clip: bool,
}

/// Task `k`'s replay of a set's run.
pub(crate) fn replays(set: &TaskSet, cfg: &Config) -> Vec<Replay> {
    let spec = set.agent_spec();
    (0..set.len())
        .map(|_| Replay::new(spec.obs_dim, spec.action_dim, cfg.train.replay_capacity))
        .collect()
}

fn padded(v: &[f32], width: usize) -> Vec<f32> {
    let mut v = v.to_vec();
    v.resize(width, 0.0);
    v
}

impl Collector {
    /// Starts every task's simulator (not yet reset).
    /// `maps[k]`: task `k`'s reward map ([`TaskSet::reward_map`]).
    pub(crate) fn new(
        set: &TaskSet,
        cfg: &Config,
        maps: &[Option<(RewardRange, RewardRange)>],
        seed: u64,
    ) -> Result<Self, String> {
        let envs = (0..set.len())
            .map(|k| {
                let (name, options) = set.env_of(k);
                env::make_with(&name, options)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let agent = set.agent_spec();
        Ok(Self {
            envs,
            episodes: vec![Episode::default(); set.len()],
            maps: maps.to_vec(),
            seeds: (0..set.len())
                .map(|k| task_seed(seed, k, set.len()))
                .collect(),
            specs: (0..set.len()).map(|k| set.spec(k).clone()).collect(),
            names: set.tasks.iter().map(|t| t.name.clone()).collect(),
            obs_width: agent.obs_dim,
            action_width: agent.action_dim,
            random_steps: cfg.train.random_steps,
            clip: cfg.train.clip_rewards,
        })
    }

    fn single(&self) -> bool {
        self.envs.len() == 1
    }

    /// Every task's first episode.
    pub(crate) fn start(&mut self) -> Result<(), String> {
        for (k, env) in self.envs.iter_mut().enumerate() {
            self.episodes[k] = Episode {
                obs: env.reset(episode_seed(self.seeds[k], 0))?,
                ..Episode::default()
            };
        }
        Ok(())
    }

    /// The episodes of a checkpoint: a set of one's from `state.json`, a larger set's
    /// from `tasks.json`; each simulator restored mid-episode where it exported its
    /// state, else a new episode started.
    pub(crate) fn restore(&mut self, restored: &Restored) -> Result<(), String> {
        match &restored.episodes {
            None => {
                let mut e = restored.state.episode();
                let named = |m: String| restored.named(files::STATE, m);
                match &e.env_state {
                    Some(s) => {
                        self.envs[0]
                            .restore(s)
                            .map_err(|m| named(format!("env_state: {m}")))?;
                        if e.obs.len() != self.specs[0].obs_dim {
                            return Err(named(format!(
                                "obs has {} values, env {} observes {}",
                                e.obs.len(),
                                self.specs[0].name,
                                self.specs[0].obs_dim
                            )));
                        }
                    }
                    None => e.obs = self.envs[0].reset(episode_seed(self.seeds[0], e.episode))?,
                }
                self.episodes[0] = e;
            }
            Some(episodes) => {
                let named = |m: String| restored.named(files::EPISODES, m);
                if episodes.len() != self.envs.len() {
                    return Err(named(format!(
                        "{} tasks, the set has {}",
                        episodes.len(),
                        self.envs.len()
                    )));
                }
                for (k, (env, e)) in self.envs.iter_mut().zip(episodes).enumerate() {
                    let name = &self.names[k];
                    if e.obs.len() != self.specs[k].obs_dim || e.obs.iter().any(|x| !x.is_finite())
                    {
                        return Err(named(format!("task {name}: a damaged observation")));
                    }
                    let mut e = e.clone();
                    match &e.env_state {
                        Some(s) => env
                            .restore(s)
                            .map_err(|m| named(format!("task {name}: {m}")))?,
                        None => e.obs = env.reset(episode_seed(self.seeds[k], e.episode))?,
                    }
                    self.episodes[k] = e;
                }
            }
        }
        Ok(())
    }

    /// Every task's simulator takes one step; its transition goes to its replay.
    /// `state` counts the clipped rewards.
    pub(crate) fn step(
        &mut self,
        agent: &Agent,
        replays: &mut [Replay],
        rng: &mut ChaCha8Rng,
        state: &mut LoopState,
    ) -> Result<(), String> {
        for (k, replay) in replays.iter_mut().enumerate() {
            let spec = &self.specs[k];
            let e = &mut self.episodes[k];
            let obs = padded(&e.obs, self.obs_width);
            let action: Vec<f32> = if replay.len < self.random_steps {
                let own: Vec<f32> = (0..spec.action_dim)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                padded(&own, self.action_width)
            } else {
                agent.act(&obs, k as u32, rng)
            };
            let s = self.envs[k]
                .step(&action[..spec.action_dim])
                .map_err(|m| of_task(&self.names, k, m))?;
            e.episode_return += s.reward;
            let reward = bounded_reward(s.reward, spec, self.clip)?;
            state.clipped_rewards += u64::from(reward != s.reward);
            let stored = match &self.maps[k] {
                // A terminal state enters s⁺ with c = R₋/(R₋ + R₊): the shared range must
                // give it the task's own c for the map to keep Eq. (6)'s targets.
                Some((own, shared))
                    if s.terminated
                        && (own.terminal_success() - shared.terminal_success()).abs() > 1e-12 =>
                {
                    return Err(format!(
                        "task {} terminated, and its bounds [{}, {}] give a terminal state \
                         another success probability than the set's [{}, {}]",
                        self.names[k], own.lo, own.hi, shared.lo, shared.hi
                    ));
                }
                Some((own, shared)) => own.map_into(shared, reward),
                None => reward,
            };
            let end = s.terminated || s.truncated;
            replay.push(Transition {
                obs: &obs,
                action: &action,
                reward: stored as f32,
                next_obs: &padded(&s.obs, self.obs_width),
                terminated: s.terminated,
                episode_end: end,
                task: k as u32,
            });
            e.obs = s.obs;
            if end {
                e.last_return = Some(e.episode_return);
                e.episode_return = 0.0;
                e.episode += 1;
                e.obs = self.envs[k]
                    .reset(episode_seed(self.seeds[k], e.episode))
                    .map_err(|m| of_task(&self.names, k, m))?;
            }
        }
        Ok(())
    }

    /// Each simulator's mid-episode state into its episode, for a checkpoint.
    pub(crate) fn snapshot(&mut self) {
        for (e, env) in self.episodes.iter_mut().zip(&self.envs) {
            e.env_state = env.snapshot();
        }
    }

    /// The last finished training episode's return of a set of one (the metrics'
    /// `train_return` and the progress line).
    pub(crate) fn last_return(&self) -> Option<f64> {
        match self.single() {
            true => self.episodes[0].last_return,
            false => None,
        }
    }
}

/// An error of task `k` of a multitask set carries the task's name.
fn of_task(names: &[String], k: usize, e: String) -> String {
    match names.len() {
        1 => e,
        _ => format!("task {}: {e}", names[k]),
    }
}

/// A training reward inside the task's `[−R₋, R₊]` (Definition 4.3 needs the bound), or
/// clipped into it when `clip` is on; otherwise an error naming the value.
pub(crate) fn bounded_reward(r: f64, spec: &EnvSpec, clip: bool) -> Result<f64, String> {
    let range = spec.reward_range;
    if (range.lo..=range.hi).contains(&r) {
        Ok(r)
    } else if clip {
        Ok(r.clamp(range.lo, range.hi))
    } else {
        Err(format!(
            "{}: reward {r} is outside the task's range [{}, {}] (set train.clip_rewards = \
             true to clip and count such rewards)",
            spec.name, range.lo, range.hi
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EnvSpec {
        EnvSpec {
            name: "d4rl/x".into(),
            obs_dim: 1,
            action_dim: 1,
            reward_range: RewardRange::new(-1.0, 2.0).unwrap(),
            max_episode_steps: 10,
            reports_success: false,
        }
    }

    #[test]
    fn rewards_outside_the_range_stop_the_run_unless_clipping_is_asked_for() {
        assert_eq!(bounded_reward(2.0, &spec(), false), Ok(2.0));
        let e = bounded_reward(2.5, &spec(), false).unwrap_err();
        assert!(
            e.contains("d4rl/x: reward 2.5 is outside") && e.contains("[-1, 2]"),
            "{e}"
        );
        assert!(e.contains("clip_rewards"), "{e}");
        assert_eq!(bounded_reward(2.5, &spec(), true), Ok(2.0));
        assert_eq!(bounded_reward(-7.0, &spec(), true), Ok(-1.0));
    }
}
