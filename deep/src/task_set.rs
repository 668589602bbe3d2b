//! The tasks one agent trains on. A single environment is a set of one; a multitask set
//! is MT80's (Section 5.1, Appendix A.2–A.3: TD-MPC2's MT80 tasks), a named subset of a
//! suite, or native tasks that differ in dynamics and reward scale. Inputs are padded to
//! the set's widest observation and action with per-task action masks (the agent's
//! task embedding and per-task temperatures: [`crate::agent`]).
//!
//! The set owns each task's reward bounds and where the agent poses them
//! ([`TaskSet::reward_map`], `agent.task_bounds`): every path of the loop, offline and
//! online, takes a task's rewards through the same map.

use crate::config::{Protocol, TaskBounds};
use crate::dataset::Dataset;
use crate::env::suites::{self, Task};
use crate::env::{self, EnvOptions, EnvSpec};
use crate::heads::Rule;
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

    /// `agent.task_bounds`, or where it is absent (configs written before the key) the
    /// choice the protocol always made: one union construction offline (MT80), each
    /// task in its own bounds otherwise.
    pub fn bounds(configured: Option<TaskBounds>, protocol: Protocol) -> TaskBounds {
        configured.unwrap_or(match protocol {
            Protocol::Offline => TaskBounds::Union,
            _ => TaskBounds::PerTask,
        })
    }

    /// Where task `k`'s rewards go before a rule sees them, for `rule` under `bounds`:
    /// with per-task bounds the Ps⁺ rules pose every task in its own `[−R₋, R₊]`
    /// (Definition 4.3 per task), so their rewards are carried from the task's range into
    /// the set's by [`RewardRange::map_into`], which keeps each `(R₋ + r)/(R₋ + R₊)` and
    /// so each success target of Eq. (6) exactly. TD regresses raw returns, and the
    /// binned rules (HL-Gauss, Distributional, two-hot) have one support for the set (one
    /// head), the union of the ranges: they see raw rewards, as every rule does under
    /// union bounds. `None`: used as they are.
    pub fn reward_map(
        &self,
        rule: &Rule,
        bounds: TaskBounds,
        k: usize,
    ) -> Option<(RewardRange, RewardRange)> {
        let own = self.tasks[k].reward;
        let shared = self.agent_spec().reward_range;
        let success_rule = matches!(rule, Rule::PsPlus | Rule::PsPlusLog | Rule::BetaKl { .. });
        (bounds == TaskBounds::PerTask && success_rule && own != shared).then_some((own, shared))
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
/// per-step termination-success probability `(R₋ + r)/(R₋ + R₊)` × 100 (Definition 4.3),
/// which is free of the task's reward scale, so tasks of different scales average.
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
