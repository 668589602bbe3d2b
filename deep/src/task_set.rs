//! The tasks one agent trains on. A single environment is a set of one; a multitask set
//! is MT80's (Section 5.1, Appendix A.2–A.3: TD-MPC2's MT80 tasks), a named subset of a
//! suite, or native tasks that differ in dynamics and reward scale. Inputs are padded to
//! the set's widest observation and action with per-task action masks (the agent's
//! task embedding and per-task temperatures: [`crate::agent`]).
//!
//! The set owns each task's reward bounds and where the agent poses them
//! ([`TaskSet::reward_map`], `agent.task_bounds`): every path of the loop, offline and
//! online, takes a task's rewards through the same map.

use crate::config::{AgentConfig, Protocol, RuleName, TaskBounds};
use crate::dataset::Dataset;
use crate::env::suites::{self, Task};
use crate::env::{self, EnvOptions, EnvSpec};
use successrl_tabular::reward_range::RewardRange;

/// The tasks of one suite that one agent trains on: `all`, TD-MPC2's `mt30` (MT80's 30
/// DeepMind-Control tasks), or names `a,b,…`, in the suite's order (the agent's task
/// index is the position in the set); or one environment of any kind
/// ([`TaskSet::single`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSet {
    pub suite: String,
    /// How the set was named (`all`, `mt30`, `a,b`): a multitask run's environment is
    /// `suite/label`.
    pub label: String,
    pub tasks: Vec<Task>,
    /// Each task's facts as its simulator serves them, in set order.
    specs: Vec<EnvSpec>,
    /// A single own environment's options (module, bounds, episode length; empty
    /// otherwise).
    options: EnvOptions,
    /// A set of one: the environment's own name (`pendulum`, `d4rl/hopper`,
    /// `gymnasium:ID`).
    single: Option<String>,
}

impl TaskSet {
    /// A multitask set of `suite` (at least two tasks; one task is [`TaskSet::single`]).
    pub fn parse(suite: &str, names: &str) -> Result<Self, String> {
        if suite == suites::NATIVE {
            return Self::native(names);
        }
        let all = suites::suite(suite)?;
        let tasks: Vec<Task> = match names {
            "all" => all,
            "mt30" if suite == "mt80" => all.into_iter().filter(|t| t.source == "dmc").collect(),
            list => {
                let wanted: Vec<&str> = list.split(',').map(str::trim).collect();
                if wanted.iter().any(|w| w.is_empty()) {
                    return Err(format!("--tasks `{list}`: an empty task name"));
                }
                for w in &wanted {
                    suites::find(suite, w)?;
                    if wanted.iter().filter(|x| *x == w).count() > 1 {
                        return Err(format!("--tasks `{list}`: `{w}` is named twice"));
                    }
                }
                all.into_iter()
                    .filter(|t| wanted.contains(&t.name.as_str()))
                    .collect()
            }
        };
        if tasks.len() < 2 {
            return Err(format!(
                "--tasks `{names}`: a multitask run needs at least two tasks (one task: --task)"
            ));
        }
        Ok(Self::of(suite, names, tasks))
    }

    /// Native environments `a,b,…` (pendulum variants; at least two).
    fn native(names: &str) -> Result<Self, String> {
        let list: Vec<&str> = names.split(',').map(str::trim).collect();
        if list.len() < 2 {
            return Err(format!(
                "--tasks `{names}`: a multitask run needs at least two tasks (one: --env)"
            ));
        }
        let mut tasks = Vec::new();
        for (index, name) in list.iter().enumerate() {
            if name.is_empty() {
                return Err(format!("--tasks `{names}`: an empty task name"));
            }
            if list[..index].contains(name) {
                return Err(format!("--tasks `{names}`: `{name}` is named twice"));
            }
            tasks.push(Task::native(name, index).map_err(|e| format!("--tasks: {e}"))?);
        }
        Ok(Self::of(suites::NATIVE, names, tasks))
    }

    fn of(suite: &str, label: &str, tasks: Vec<Task>) -> Self {
        Self {
            suite: suite.into(),
            label: label.into(),
            specs: tasks.iter().map(Task::spec).collect(),
            tasks,
            options: EnvOptions::default(),
            single: None,
        }
    }

    /// One environment as a set of one: a registry task (`suite/task`), the native
    /// pendulum or a variant, or an own environment with its `options`.
    pub fn single(env_name: &str, options: &EnvOptions) -> Result<Self, String> {
        let spec = env::describe_with(env_name, options)?;
        let task = match env_name.split_once('/') {
            Some((suite, name)) if !env_name.contains(':') => suites::find(suite, name)?,
            // The native pendulum and own environments state their own facts.
            _ => Task::stated(env_name, 0, &spec),
        };
        Ok(Self {
            suite: task.suite.clone(),
            label: task.name.clone(),
            tasks: vec![task],
            specs: vec![spec],
            options: options.clone(),
            single: Some(env_name.into()),
        })
    }

    /// Tasks in the set.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Never true (a set has at least one task); for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// A set of one environment: it trains, evaluates and checkpoints as a single-task
    /// run (no per-task tables, its episode in `state.json`).
    pub fn is_single(&self) -> bool {
        self.single.is_some()
    }

    /// The run's environment: a single environment's name, or `suite/label`.
    pub fn env_name(&self) -> String {
        match &self.single {
            Some(name) => name.clone(),
            None => format!("{}/{}", self.suite, self.label),
        }
    }

    /// Task `k`'s environment name and options, for [`env::make_rendering`].
    pub fn env_of(&self, k: usize) -> (String, &EnvOptions) {
        match &self.single {
            Some(name) => (name.clone(), &self.options),
            None => (self.tasks[k].env_name(), &self.options),
        }
    }

    /// Task `k`'s facts (its own widths and bounds).
    pub fn spec(&self, k: usize) -> &EnvSpec {
        &self.specs[k]
    }

    /// The own environment's options of a set of one (empty otherwise).
    pub fn env_options(&self) -> &EnvOptions {
        &self.options
    }

    /// What the agent sees: the set's widest observation and action, the union of the
    /// tasks' reward ranges (the rules' supports and the critic's success construction of
    /// Definition 4.3 are shared), the longest episode. A set of one: its task's facts.
    pub fn agent_spec(&self) -> EnvSpec {
        if self.is_single() {
            return self.specs[0].clone();
        }
        let max = |f: fn(&Task) -> usize| self.tasks.iter().map(f).max().unwrap_or(0);
        let lo = self
            .tasks
            .iter()
            .map(|t| t.reward.lo)
            .fold(f64::INFINITY, f64::min);
        let hi = self
            .tasks
            .iter()
            .map(|t| t.reward.hi)
            .fold(f64::NEG_INFINITY, f64::max);
        EnvSpec {
            name: self.env_name(),
            obs_dim: max(|t| t.obs_dim),
            action_dim: max(|t| t.action_dim),
            reward_range: RewardRange::new(lo, hi).expect("the tasks' ranges are valid"),
            max_episode_steps: max(|t| t.episode_steps),
            reports_success: self.tasks.iter().any(|t| t.source == "metaworld"),
        }
    }

    /// `agent.task_bounds` of a new run, or where it is absent one policy for every
    /// protocol, offline and online: each task in its own bounds for the Ps⁺ rules
    /// (Definition 4.3 posed per task, as Section 4.3 poses the construction of a task)
    /// and raw rewards (the union) for TD and the binned rules, the paper's agents. A run
    /// records the choice in its `config.toml`.
    pub fn bounds(configured: Option<TaskBounds>, rule: RuleName) -> TaskBounds {
        let success_rule = matches!(
            rule,
            RuleName::PsPlus | RuleName::PsPlusLog | RuleName::PsPlusBeta
        );
        configured.unwrap_or(match success_rule {
            true => TaskBounds::PerTask,
            false => TaskBounds::Union,
        })
    }

    /// The bounds of a run whose stored `config.toml` was written before runs recorded
    /// them (absent key): what such runs did, one union construction offline (MT80) and
    /// [`TaskSet::bounds`]' choice online, so that they resume and calibrate as trained.
    pub fn stored_bounds(
        configured: Option<TaskBounds>,
        protocol: Protocol,
        rule: RuleName,
    ) -> TaskBounds {
        match (configured, protocol) {
            (None, Protocol::Offline) => TaskBounds::Union,
            _ => Self::bounds(configured, rule),
        }
    }

    /// The agent's facts for a run of `agent` posing its tasks under `bounds`:
    /// [`TaskSet::agent_spec`], with the reward range `agent.task_range` where it is given
    /// (per-task bounds of a multitask set only: the range the tasks are carried into).
    pub fn posed_spec(&self, agent: &AgentConfig, bounds: TaskBounds) -> Result<EnvSpec, String> {
        let mut spec = self.agent_spec();
        if let Some([lo, hi]) = agent.task_range {
            if self.is_single() {
                return Err(
                    "agent.task_range: a single-task run keeps its task's own range; \
                            the key is for multitask sets"
                        .into(),
                );
            }
            if bounds != TaskBounds::PerTask {
                return Err(
                    "agent.task_range: the range the tasks are carried into needs \
                            agent.task_bounds = \"per-task\""
                        .into(),
                );
            }
            spec.reward_range =
                RewardRange::new(lo, hi).map_err(|e| format!("agent.task_range: {e}"))?;
        }
        Ok(spec)
    }

    /// Where task `k`'s rewards go before the rule sees them under `bounds`, the same for
    /// every rule: with per-task bounds each task is posed in its own `[−R₋, R₊]`, its
    /// rewards carried from its range into the agent's `shared` one ([`TaskSet::posed_spec`]:
    /// the set's union unless `agent.task_range` says otherwise) by [`RewardRange::map_into`], which
    /// keeps each `(R₋ + r)/(R₋ + R₊)`. For the Ps⁺ rules that is Definition 4.3 per task
    /// (each success target of Eq. (6) exactly); for TD it is per-task reward
    /// normalisation by the known bounds; for the binned rules (one support for the set,
    /// the union's value range) every task's values span the whole support. Under union
    /// bounds every rule sees raw rewards. `None`: used as they are.
    pub fn reward_map(
        &self,
        bounds: TaskBounds,
        shared: RewardRange,
        k: usize,
    ) -> Option<(RewardRange, RewardRange)> {
        let own = self.tasks[k].reward;
        (bounds == TaskBounds::PerTask && own != shared).then_some((own, shared))
    }

    /// The view of multitask `data` that the set trains on ([`Dataset::select_tasks`]):
    /// its tasks' episodes, each under its position in the set.
    pub fn select(&self, data: Dataset) -> Result<Dataset, String> {
        let indices: Vec<u32> = self.tasks.iter().map(|t| t.index as u32).collect();
        let names: Vec<String> = self.tasks.iter().map(Task::env_name).collect();
        data.select_tasks(&indices, &names)
    }

    pub fn action_dims(&self) -> Vec<usize> {
        self.specs.iter().map(|s| s.action_dim).collect()
    }
}

/// One task's score on 0–100. MT80 as TD-MPC2 scores it (`tdmpc2/evaluate.py`):
/// Meta-World success rate × 100, DeepMind-Control return ÷ 10. A native task: its mean
/// per-step termination-success probability `p(r) = (R₋ + r)/(R₋ + R₊)` × 100 (Definition
/// 4.3), which is free of the task's reward scale, so tasks of different scales average.
///
/// The mean runs over the task's whole time limit `T`. An episode that terminates at
/// `τ < T` spends its remaining `T − τ` steps in Definition 4.3's absorbing outcome,
/// reached from a terminal state with probability `R₋/(R₋ + R₊) = p(0)`: its score is
/// `p(Σ r / T)`, the return over `T` with the missing steps at that terminal probability.
/// It is the affine image of the return, so it ranks episodes as the MDP's own return
/// does (where `R₊ = 0` an early end scores high: a terminal state's value 0 is the best
/// such a task gives).
pub fn task_score(task: &Task, mean_return: f64, success_rate: f64) -> f64 {
    match task.source.as_str() {
        "metaworld" => 100.0 * success_rate,
        suites::NATIVE => {
            let per_step = mean_return / task.episode_steps as f64;
            100.0 * task.reward.termination_success(per_step)
        }
        _ => mean_return / 10.0,
    }
}

/// The [`task_score`] of a uniform-random policy (every action dimension uniform in
/// `[−1, 1]`, as the warm-up acts) on environment `env_name` (`pendulum-r100`,
/// `mt80/walker-walk`), over `episodes` episodes seeded from `seed`: the floor a learned
/// agent's score is read against.
pub fn random_policy_score(env_name: &str, episodes: usize, seed: u64) -> Result<f64, String> {
    use rand::{Rng, SeedableRng};
    let set = TaskSet::single(env_name, &EnvOptions::default())?;
    let (env_name, options) = set.env_of(0);
    let mut env = env::make_with(&env_name, options)?;
    let action_dim = set.spec(0).action_dim;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut returns, mut successes) = (0.0, 0usize);
    for e in 0..episodes {
        env.reset(seed.wrapping_add(e as u64))?;
        loop {
            let action: Vec<f32> = (0..action_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let s = env.step(&action)?;
            returns += s.reward;
            if s.terminated || s.truncated {
                successes += usize::from(s.success);
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(task_score(&set.tasks[0], returns / n, successes as f64 / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A native task scores its mean per-step success probability over the time limit,
    /// and an episode that terminates early spends its remaining steps at Definition
    /// 4.3's terminal success probability `R₋/(R₋ + R₊)`: recomputed step by step. A
    /// uniform-random policy's score, the tables' floor, does not depend on the scale.
    #[test]
    fn native_scores_are_per_step_success_over_the_time_limit() {
        let set = TaskSet::single("pendulum-r100", &EnvOptions::default()).unwrap();
        let task = &set.tasks[0];
        let t = task.episode_steps as f64;
        let r = task.reward;
        // Every step at the reward floor scores 0, at the ceiling 100.
        let floor = task_score(task, r.lo * t, 0.0);
        let ceiling = task_score(task, r.hi * t, 0.0);
        assert!(
            floor.abs() < 1e-9 && (ceiling - 100.0).abs() < 1e-9,
            "{floor} {ceiling}"
        );
        // Ended after 37 steps of rewards r_k: the steps' own success probabilities, then
        // the terminal state's for the rest of the limit.
        let rewards: Vec<f64> = (0..37).map(|k| r.lo * (k as f64 / 37.0)).collect();
        let p = |x: f64| (-r.lo + x) / (-r.lo + r.hi);
        let by_step =
            (rewards.iter().map(|&x| p(x)).sum::<f64>() + (t - 37.0) * r.terminal_success()) / t;
        let score = task_score(task, rewards.iter().sum(), 0.0);
        assert!(
            (score - 100.0 * by_step).abs() < 1e-9,
            "{score} vs {by_step}"
        );
        // The random floor is scale-free: the same at rewards × 0.01 and × 100.
        let small = random_policy_score("pendulum-r0.01", 3, 7).unwrap();
        let large = random_policy_score("pendulum-r100", 3, 7).unwrap();
        assert!((small - large).abs() < 1e-9, "{small} {large}");
        assert!((1.0..99.0).contains(&small), "{small}");
    }
}
