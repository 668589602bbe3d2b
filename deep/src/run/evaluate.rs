//! Evaluation with the deterministic actor `tanh μ(s)`: `eval_episodes` episodes of every
//! task of the set, seeded apart from training so evaluating never moves the training
//! generator. The simulators are started once and kept for the whole run: a set of one
//! shares its episodes among `eval_envs` simulators of its task, a larger set has one
//! simulator per task and steps `eval_envs` of them at a time. Episode `e` always has the
//! same reset seed, so a result does not depend on how many simulators share the work.

use super::metrics::TaskEval;
use crate::agent::Agent;
use crate::config::TrainConfig;
use crate::env::bridge::Render;
use crate::env::{self, Environment};
use crate::seeds::eval_seed;
use crate::task_set::{TaskSet, task_score};

/// The evaluation simulators of a run, each with the task it runs.
pub(crate) struct Evaluator {
    sims: Vec<(usize, Box<dyn Environment>)>,
    episodes: usize,
    at_once: usize,
}

impl Evaluator {
    /// Starts the simulators; with `render`, the first one records (it runs each
    /// evaluation's first episode of a set of one).
    pub(crate) fn new(
        set: &TaskSet,
        t: &TrainConfig,
        render: Option<&Render>,
    ) -> Result<Self, String> {
        let episodes = t.eval_episodes.max(1);
        let sims = match set.is_single() {
            true => {
                let (name, options) = set.env_of(0);
                (0..t.eval_envs.min(episodes).max(1))
                    .map(|k| {
                        let render = render.filter(|_| k == 0);
                        Ok((0, env::make_rendering(&name, options, render)?))
                    })
                    .collect::<Result<Vec<_>, String>>()?
            }
            false => (0..set.len())
                .map(|k| {
                    let (name, options) = set.env_of(k);
                    Ok((k, env::make_with(&name, options)?))
                })
                .collect::<Result<Vec<_>, String>>()?,
        };
        Ok(Self {
            sims,
            episodes,
            at_once: t.eval_envs.max(1),
        })
    }

    /// Records the next evaluation's first episode to `path` ([`Environment::record_next_episode`]).
    pub(crate) fn record_next_episode(&mut self, path: &std::path::Path) -> Result<(), String> {
        self.sims[0].1.record_next_episode(path)
    }

    /// Evaluation `index` of every task; observations are zero-padded to the agent's width
    /// and only a task's own action dimensions reach its simulator. `None`: a stop was
    /// requested before it ended ([`lockstep_episodes`]).
    pub(crate) fn run(
        &mut self,
        agent: &Agent,
        set: &TaskSet,
        seed: u64,
        index: usize,
    ) -> Result<Option<Vec<TaskEval>>, String> {
        let (width, episodes) = (set.agent_spec().obs_dim, self.episodes);
        let tasks = set.len();
        let mut returns = vec![vec![0.0; episodes]; tasks];
        let mut successes = vec![vec![false; episodes]; tasks];
        let per_chunk = match set.is_single() {
            true => self.sims.len(),
            false => self.at_once,
        };
        for chunk in self.sims.chunks_mut(per_chunk) {
            let task_of: Vec<usize> = chunk.iter().map(|(k, _)| *k).collect();
            // Simulator `i` runs the next episode of its task; slot `task · episodes + e`.
            let mut handed = vec![0; tasks];
            let next = |i: usize| {
                let k = task_of[i];
                let e = handed[k];
                handed[k] += 1;
                (e < episodes).then(|| (k * episodes + e, eval_seed(seed, index, episodes, e)))
            };
            let act = |i: usize, obs: &[f32]| {
                let k = task_of[i];
                let mut padded = obs.to_vec();
                padded.resize(width, 0.0);
                let mut action = agent.act_deterministic(&padded, k as u32);
                action.truncate(set.spec(k).action_dim);
                action
            };
            let mut envs: Vec<&mut Box<dyn Environment>> =
                chunk.iter_mut().map(|(_, env)| env).collect();
            let Some(done) = lockstep_episodes(&mut envs, next, act)? else {
                return Ok(None);
            };
            for e in done {
                returns[e.slot / episodes][e.slot % episodes] = e.ret;
                successes[e.slot / episodes][e.slot % episodes] = e.success;
            }
        }
        set.tasks
            .iter()
            .enumerate()
            .map(|(k, task)| {
                let n = episodes as f64;
                let mean = returns[k].iter().sum::<f64>() / n;
                let std = (returns[k].iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
                let success = if set.spec(k).reports_success {
                    successes[k].iter().filter(|s| **s).count() as f64 / n
                } else {
                    f64::NAN
                };
                let rate = if success.is_nan() { 0.0 } else { success };
                Ok(TaskEval {
                    task: task.name.clone(),
                    mean_return: mean,
                    return_std: std,
                    success,
                    score: task_score(task, mean, rate),
                })
            })
            .collect::<Result<Vec<_>, String>>()
            .map(Some)
    }
}

/// An episode that ended: its slot, return and success.
pub(crate) struct Ended {
    pub(crate) slot: usize,
    pub(crate) ret: f64,
    pub(crate) success: bool,
}

/// Steps `envs` in lockstep — every running one is sent its action before any is read,
/// so simulators in child processes step at the same time — each running the episodes
/// `next(k)` hands environment `k` (an episode's slot and reset seed) until it hands none,
/// acting with `act(k, obs)`. Returns every episode's slot, return and success, or `None`
/// when a stop is requested ([`crate::stop_request`]) before the last episode ends: an
/// episode of a slow simulator can take hours, and a run stops mid-episode.
pub(crate) fn lockstep_episodes(
    envs: &mut [&mut Box<dyn Environment>],
    mut next: impl FnMut(usize) -> Option<(usize, u64)>,
    act: impl Fn(usize, &[f32]) -> Vec<f32>,
) -> Result<Option<Vec<Ended>>, String> {
    let mut done = Vec::new();
    // Per environment: the running episode (its return so far) and its observation.
    let mut running: Vec<Option<(Ended, Vec<f32>)>> = Vec::with_capacity(envs.len());
    let start = |slot| Ended {
        slot,
        ret: 0.0,
        success: false,
    };
    for (k, env) in envs.iter_mut().enumerate() {
        running.push(match next(k) {
            Some((slot, reset)) => Some((start(slot), env.reset(reset)?)),
            None => None,
        });
    }
    while running.iter().any(Option::is_some) {
        if crate::stop_request::requested().is_some() {
            return Ok(None);
        }
        for (k, (env, slot)) in envs.iter_mut().zip(&running).enumerate() {
            if let Some((_, obs)) = slot {
                env.send(&act(k, obs))?;
            }
        }
        for (k, (env, slot)) in envs.iter_mut().zip(running.iter_mut()).enumerate() {
            let Some((episode, obs)) = slot else {
                continue;
            };
            let s = env.receive()?;
            episode.ret += s.reward;
            if s.terminated || s.truncated {
                episode.success = s.success;
                let next_episode = match next(k) {
                    Some((e, reset)) => Some((start(e), env.reset(reset)?)),
                    None => None,
                };
                done.push(std::mem::replace(slot, next_episode).expect("running").0);
            } else {
                *obs = s.obs;
            }
        }
    }
    Ok(Some(done))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::nets::MlpShape;
    use burn::tensor::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The simulators are started once and kept: an evaluation on them gives what fresh
    /// simulators give, for a set of one (its episodes shared among `eval_envs`) and for a
    /// larger set (one simulator per task).
    #[test]
    fn kept_simulators_evaluate_as_fresh_ones_would() {
        let sets = [
            TaskSet::single("pendulum", &Default::default()).unwrap(),
            TaskSet::parse("native", "pendulum-r0.01,pendulum-m2-r100").unwrap(),
        ];
        for set in sets {
            let mut c = Config::preset("pendulum").unwrap();
            c.agent.actor = MlpShape::residual(8, 2);
            c.agent.critic = MlpShape::residual(8, 2);
            c.train.eval_episodes = 3;
            c.train.eval_envs = 2;
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let (spec, dims) = (set.agent_spec(), set.action_dims());
            let agent = Agent::new(&c.agent, &spec, &dims, &Device::flex(), &mut rng).unwrap();
            let mut kept = Evaluator::new(&set, &c.train, None).unwrap();
            let sims = if set.is_single() { 2 } else { set.len() };
            assert_eq!(kept.sims.len(), sims);
            let first = kept.run(&agent, &set, 1, 0).unwrap().unwrap();
            let second = kept.run(&agent, &set, 1, 1).unwrap().unwrap();
            let mut fresh = Evaluator::new(&set, &c.train, None).unwrap();
            // Debug forms compare NaN (no success signal) as equal.
            let seen = |e: &[TaskEval]| format!("{e:?}");
            assert_eq!(
                seen(&second),
                seen(&fresh.run(&agent, &set, 1, 1).unwrap().unwrap())
            );
            assert_ne!(
                seen(&first),
                seen(&second),
                "each evaluation has its own seeds"
            );
            assert_eq!(first.len(), set.len());
        }
    }
}
