//! The task registry of the benchmark suites of Appendix A (`d4rl`, `exorl`, `mt80`) and
//! the bridge's self-test suite `debug`, read from `tasks.toml` beside this file: each
//! task's simulator id, dimensions, episode length, action repeat, reward bounds (with
//! where each bound comes from), dataset and reference scores (with their source).

use super::EnvSpec;
use serde::Deserialize;
use std::collections::BTreeMap;
use successrl_tabular::reward_range::RewardRange;

const REGISTRY: &str = include_str!("tasks.toml");

/// Suites in the order `successrl tasks` lists them.
pub const SUITES: [&str; 4] = ["d4rl", "exorl", "mt80", "debug"];

/// One task, with its suite's defaults filled in.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub suite: String,
    pub name: String,
    /// Position in the suite (the task-embedding index on MT80).
    pub index: usize,
    /// `gymnasium`, `dmc` or `metaworld` (the bridge's constructors).
    pub source: String,
    /// The simulator's own id (`HalfCheetah-v5`, `walker/run`, `reach`, …).
    pub id: String,
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Agent steps per episode (after the action repeat); then a truncation.
    pub episode_steps: usize,
    pub action_repeat: usize,
    /// `[−R₋, R₊]` of one agent step's reward (Definition 4.3).
    pub reward: RewardRange,
    pub reward_source: String,
    /// The task's own discount where the suite defines one (MT80).
    pub discount: Option<f64>,
    /// Sizes multitask data pads observations and actions to (MT80).
    pub pad: Option<(usize, usize)>,
    pub dataset: Option<String>,
    /// Reference returns `[min, max]` of the D4RL normalised score.
    pub ref_scores: Option<[f64; 2]>,
    /// Where `ref_scores` come from (required with them).
    pub ref_scores_source: Option<String>,
    /// A deliberate misbehaviour of the child (`debug` suite only).
    pub fault: Option<String>,
}

impl Task {
    /// The environment facts the runner needs (what the bridge serves).
    pub fn spec(&self) -> EnvSpec {
        EnvSpec {
            name: self.env_name(),
            obs_dim: self.obs_dim,
            action_dim: self.action_dim,
            reward_range: self.reward,
            max_episode_steps: self.episode_steps,
            reports_success: self.source == "metaworld",
        }
    }

    /// `suite/name`, the environment name the runner takes (a native task's own name).
    pub fn env_name(&self) -> String {
        match self.suite.as_str() {
            NATIVE => self.name.clone(),
            suite => format!("{suite}/{}", self.name),
        }
    }

    /// A native environment (`pendulum` and its variants) as task `index` of a set, with
    /// the facts it states itself.
    pub fn native(name: &str, index: usize) -> Result<Self, String> {
        if name.contains('/') || name.contains(':') {
            return Err(format!(
                "`{name}` is not a native environment (pendulum or a variant such as \
                 pendulum-m2-r100)"
            ));
        }
        Ok(Self::stated(name, index, &super::describe(name)?))
    }

    /// An environment outside the registry (native or own) as task `index`, with the
    /// facts `spec` states: no suite but [`NATIVE`], no dataset, no reference scores.
    pub fn stated(name: &str, index: usize, spec: &EnvSpec) -> Self {
        Self {
            suite: NATIVE.into(),
            name: name.into(),
            index,
            source: NATIVE.into(),
            id: name.into(),
            obs_dim: spec.obs_dim,
            action_dim: spec.action_dim,
            episode_steps: spec.max_episode_steps,
            action_repeat: 1,
            reward: spec.reward_range,
            reward_source: "the environment's own bounds".into(),
            discount: None,
            pad: None,
            dataset: None,
            ref_scores: None,
            ref_scores_source: None,
            fault: None,
        }
    }
}

/// The suite name of the runner's native environments in a task set.
pub const NATIVE: &str = "native";

/// TD-MPC2's per-task discount from the episode length: `frac = steps/5`,
/// `γ = clip((frac − 1)/frac, 0.95, 0.995)`.
pub fn tdmpc2_discount(episode_steps: usize) -> f64 {
    let frac = episode_steps as f64 / 5.0;
    ((frac - 1.0) / frac).clamp(0.95, 0.995)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    suites: BTreeMap<String, SuiteEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteEntry {
    about: String,
    obs_pad: Option<usize>,
    action_pad: Option<usize>,
    #[serde(default)]
    task_discount: bool,
    #[serde(default)]
    defaults: BTreeMap<String, Fields>,
    tasks: Vec<TaskEntry>,
}

/// The keys a suite's `defaults.<source>` may give its tasks.
#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Fields {
    episode_steps: Option<usize>,
    action_repeat: Option<usize>,
    reward: Option<[f64; 2]>,
    reward_source: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskEntry {
    name: String,
    source: String,
    id: String,
    obs_dim: usize,
    action_dim: usize,
    #[serde(flatten)]
    fields: Fields,
    dataset: Option<String>,
    ref_scores: Option<[f64; 2]>,
    ref_scores_source: Option<String>,
    fault: Option<String>,
}

/// Every task of every suite, in registry order.
pub fn all() -> Vec<Task> {
    parse(REGISTRY).expect("deep/src/env/tasks.toml is checked by the unit tests")
}

/// A suite's one-line description.
pub fn about(name: &str) -> Result<String, String> {
    suite(name)?;
    let file: File = toml::from_str(REGISTRY).map_err(|e| format!("tasks.toml: {e}"))?;
    Ok(file.suites[name].about.clone())
}

/// The tasks of one suite.
pub fn suite(name: &str) -> Result<Vec<Task>, String> {
    if !SUITES.contains(&name) {
        return Err(format!(
            "unknown suite `{name}` (available: {})",
            SUITES.join(", ")
        ));
    }
    Ok(all().into_iter().filter(|t| t.suite == name).collect())
}

/// A task by suite and name.
pub fn find(suite_name: &str, task: &str) -> Result<Task, String> {
    let tasks = suite(suite_name)?;
    tasks
        .iter()
        .find(|t| t.name == task)
        .cloned()
        .ok_or_else(|| {
            let names: Vec<&str> = tasks.iter().map(|t| t.name.as_str()).collect();
            format!(
                "suite {suite_name} has no task `{task}` (available: {})",
                names.join(", ")
            )
        })
}

fn parse(text: &str) -> Result<Vec<Task>, String> {
    let file: File = toml::from_str(text).map_err(|e| format!("tasks.toml: {e}"))?;
    let mut out = Vec::new();
    for suite_name in SUITES {
        let s = file
            .suites
            .get(suite_name)
            .ok_or_else(|| format!("tasks.toml: no suite {suite_name}"))?;
        for (index, t) in s.tasks.iter().enumerate() {
            let here = |key: &str| format!("tasks.toml: {suite_name}/{}: {key}", t.name);
            let d = s.defaults.get(&t.source).cloned().unwrap_or_default();
            let f = &t.fields;
            let episode_steps = f
                .episode_steps
                .or(d.episode_steps)
                .ok_or_else(|| here("no episode_steps"))?;
            let [lo, hi] = f.reward.or(d.reward).ok_or_else(|| here("no reward"))?;
            let reward = RewardRange::new(lo, hi).map_err(|e| here(&e.to_string()))?;
            match (&t.ref_scores, &t.ref_scores_source) {
                (Some(_), None) => return Err(here("ref_scores without ref_scores_source")),
                (None, Some(_)) => return Err(here("ref_scores_source without ref_scores")),
                _ => {}
            }
            out.push(Task {
                suite: suite_name.into(),
                name: t.name.clone(),
                index,
                source: t.source.clone(),
                id: t.id.clone(),
                obs_dim: t.obs_dim,
                action_dim: t.action_dim,
                episode_steps,
                action_repeat: f.action_repeat.or(d.action_repeat).unwrap_or(1),
                reward,
                reward_source: f
                    .reward_source
                    .clone()
                    .or(d.reward_source)
                    .ok_or_else(|| here("no reward_source"))?,
                discount: s.task_discount.then(|| tdmpc2_discount(episode_steps)),
                pad: s.obs_pad.zip(s.action_pad),
                dataset: t.dataset.clone(),
                ref_scores: t.ref_scores,
                ref_scores_source: t.ref_scores_source.clone(),
                fault: t.fault.clone(),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_parses_with_every_suite() {
        let tasks = all();
        let count = |s: &str| tasks.iter().filter(|t| t.suite == s).count();
        assert_eq!(count("d4rl"), 5);
        assert_eq!(count("exorl"), 3);
        assert_eq!(count("mt80"), 80);
        for t in &tasks {
            assert!(t.obs_dim > 0 && t.action_dim > 0, "{}", t.env_name());
            assert!(!t.reward_source.is_empty(), "{}", t.env_name());
            if let Some((o, a)) = t.pad {
                assert!(t.obs_dim <= o && t.action_dim <= a, "{}", t.env_name());
            }
        }
    }

    /// TD-MPC2's task order: 30 DMC tasks then 50 Meta-World tasks, as TD-MPC2's
    /// `TASK_SET['mt80']` (tdmpc2/common/__init__.py), with the discounts its formula gives.
    #[test]
    fn mt80_order_lengths_and_discounts() {
        let mt80 = suite("mt80").unwrap();
        assert_eq!(mt80[0].name, "walker-stand");
        assert_eq!(mt80[29].name, "pendulum-spin");
        assert_eq!(mt80[30].name, "mw-assembly");
        assert_eq!(mt80[79].name, "mw-hand-insert");
        for t in &mt80 {
            let dmc = t.index < 30;
            assert_eq!(t.source, if dmc { "dmc" } else { "metaworld" });
            assert_eq!(t.episode_steps, if dmc { 500 } else { 100 });
            assert_eq!(t.action_repeat, 2);
            assert_eq!(t.discount, Some(if dmc { 0.99 } else { 0.95 }));
            assert_eq!(t.pad, Some((39, 6)));
        }
    }

    #[test]
    fn discount_formula_is_clipped() {
        assert_eq!(tdmpc2_discount(10), 0.95);
        assert!((tdmpc2_discount(500) - 0.99).abs() < 1e-15);
        assert_eq!(tdmpc2_discount(10_000), 0.995);
    }

    #[test]
    fn unknown_names_are_listed_in_the_error() {
        let e = find("d4rl", "walker").unwrap_err();
        assert!(e.contains("halfcheetah") && e.contains("walker"), "{e}");
        assert!(suite("atari").unwrap_err().contains("d4rl, exorl"));
    }

    /// D4RL's numbers (d4rl/infos.py) on the tasks that have them, each with its source;
    /// pointmaze's come with its Minari dataset instead.
    #[test]
    fn reference_scores_are_d4rls_with_their_source() {
        let refs = |name: &str| find("d4rl", name).unwrap().ref_scores;
        assert_eq!(refs("pen"), Some([96.262799, 3076.8331017826877]));
        assert_eq!(refs("hammer"), Some([-274.856578, 12794.134825156867]));
        assert_eq!(refs("halfcheetah"), Some([-280.178953, 12135.0]));
        assert_eq!(refs("hopper"), Some([-20.272305, 3234.3]));
        assert_eq!(refs("pointmaze"), None);
        for t in all() {
            let source = t.ref_scores_source.as_deref().unwrap_or("");
            assert_eq!(
                t.ref_scores.is_some(),
                !source.is_empty(),
                "{}",
                t.env_name()
            );
            if t.ref_scores.is_some() {
                assert!(
                    source.contains("d4rl/infos.py"),
                    "{}: {source}",
                    t.env_name()
                );
            }
        }
        for name in ["halfcheetah", "hopper"] {
            let source = find("d4rl", name).unwrap().ref_scores_source.unwrap();
            assert!(source.contains("approximately"), "{name}: {source}");
        }
    }

    /// D4RL's episode lengths (d4rl/hand_manipulation_suite/__init__.py: pen 100, hammer
    /// 200) and the hammer bounds of D4RL's reward.
    #[test]
    fn adroit_tasks_follow_d4rl() {
        let pen = find("d4rl", "pen").unwrap();
        let hammer = find("d4rl", "hammer").unwrap();
        assert_eq!(pen.episode_steps, 100);
        assert_eq!(hammer.episode_steps, 200);
        assert_eq!(hammer.reward.hi, 102.0);
        assert!(hammer.reward_source.contains("D4RL's hammer_v0 formula"));
    }

    #[test]
    fn ref_scores_without_a_source_name_the_task() {
        let task = "[suites.d4rl]\nabout = \"x\"\n[[suites.d4rl.tasks]]\nname = \"a\"\n\
                    source = \"gymnasium\"\nid = \"A\"\nobs_dim = 1\naction_dim = 1\n\
                    episode_steps = 5\nreward = [0.0, 1.0]\nreward_source = \"r\"\n";
        let e = parse(&format!("{task}ref_scores = [0.0, 1.0]\n")).unwrap_err();
        assert!(
            e.contains("d4rl/a: ref_scores without ref_scores_source"),
            "{e}"
        );
        let e = parse(&format!("{task}ref_scores_source = \"D4RL\"\n")).unwrap_err();
        assert!(
            e.contains("d4rl/a: ref_scores_source without ref_scores"),
            "{e}"
        );
    }

    #[test]
    fn a_missing_reward_names_the_task() {
        let text = "[suites.d4rl]\nabout = \"x\"\n[[suites.d4rl.tasks]]\nname = \"a\"\n\
                    source = \"gymnasium\"\nid = \"A\"\nobs_dim = 1\naction_dim = 1\n\
                    episode_steps = 5\n";
        let e = parse(text).unwrap_err();
        assert!(e.contains("d4rl/a: no reward"), "{e}");
    }
}
