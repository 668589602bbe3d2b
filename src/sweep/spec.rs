//! A sweep spec (`configs/sweeps/*.toml`: suite, tasks, agents with their labels and
//! seeds, preset, steps, data) and its runs. The list is a pure function of the spec, so
//! every launcher (here, Slurm) and `--list` read the same runs in the same order; where
//! a run stands is read from its directory ([`state`]).

use crate::train::{TrainArgs, compose};
use clap::Parser;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use successrl_deep::agent::RULES;
use successrl_deep::config::toml_error;
use successrl_deep::env::suites;
use successrl_deep::run::files;
use successrl_deep::task_set::TaskSet;

/// The shipped specs, by name (`successrl sweep paper-d4rl --list` works from any
/// directory).
pub const SHIPPED: [(&str, &str); 6] = [
    (
        "embedded",
        include_str!("../../configs/sweeps/embedded.toml"),
    ),
    (
        "pendulum-reward-scale",
        include_str!("../../configs/sweeps/pendulum-reward-scale.toml"),
    ),
    (
        "pendulum-multitask",
        include_str!("../../configs/sweeps/pendulum-multitask.toml"),
    ),
    (
        "paper-d4rl",
        include_str!("../../configs/sweeps/paper-d4rl.toml"),
    ),
    (
        "paper-exorl",
        include_str!("../../configs/sweeps/paper-exorl.toml"),
    ),
    (
        "paper-mt80",
        include_str!("../../configs/sweeps/paper-mt80.toml"),
    ),
];

/// The file a running sweep leaves in its output directory.
pub const SPEC_FILE: &str = "sweep.toml";

/// The most runs one sweep may list (each is composed and checked when listed).
pub const MAX_RUNS: usize = 100_000;

/// A sweep spec as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// What the sweep reproduces, for the reader of the spec.
    #[serde(default)]
    pub about: String,
    /// `d4rl`, `exorl`, `mt80` (tasks of `successrl tasks`) or `native` (`--env`).
    pub suite: String,
    /// Task names of the suite; a multitask sweep names its task set (`all`).
    pub tasks: Vec<String>,
    /// One agent trained on all of `tasks` together (MT80; native: `a,b,…` trained
    /// online) instead of one run per task.
    #[serde(default)]
    pub multitask: bool,
    /// The base preset (configs/deep/).
    pub preset: String,
    /// Training steps (default: the preset's).
    pub steps: Option<usize>,
    /// Seeds per agent (0, 1, …), unless the agent says otherwise.
    pub seeds: usize,
    /// Offline dataset directory; `{suite}` and `{task}` are replaced.
    pub data: Option<String>,
    /// Root of the run directories.
    pub out: String,
    /// `successrl train --backend` (default: train's).
    pub backend: Option<String>,
    /// Config keys for every run, as `train`'s KEY=VALUE arguments.
    #[serde(default)]
    pub set: Vec<String>,
    pub agents: Vec<AgentSpec>,
    /// Where the spec came from, for errors.
    #[serde(skip)]
    origin: String,
}

/// One agent: a value-learning rule with its settings, under a column label.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSpec {
    /// The report's column label (the paper's: `HL-Gauss (51 bins)`).
    pub label: String,
    /// Directory name of its runs (`hl-gauss-51`).
    pub name: String,
    pub rule: String,
    /// Bins of hl-gauss, c51 and two-hot.
    pub bins: Option<usize>,
    /// ν floor of psplus-beta.
    pub nu_floor: Option<f64>,
    /// Seeds of this agent (default: the spec's).
    pub seeds: Option<usize>,
    /// Config keys of this agent's runs (after the spec's `set`).
    #[serde(default)]
    pub set: Vec<String>,
}

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Run {
    /// Position in the list (`--index`, the Slurm array index).
    #[serde(skip)]
    pub index: usize,
    pub suite: String,
    pub task: String,
    /// The agent's label.
    pub agent: String,
    pub seed: u64,
    pub out: PathBuf,
    /// The `successrl train` command, quoted for a POSIX shell.
    pub command: String,
    /// Position of the agent in the spec (the report's column order).
    #[serde(skip)]
    pub agent_index: usize,
    /// `train`'s arguments (after the word `train`).
    #[serde(skip)]
    pub args: Vec<String>,
    /// The run's last step, from its composed config.
    #[serde(skip)]
    pub total_steps: usize,
}

impl Spec {
    /// A spec by shipped name or path.
    pub fn load(name_or_path: &str) -> Result<(Self, String), String> {
        if let Some((_, text)) = SHIPPED.iter().find(|(n, _)| *n == name_or_path) {
            return Ok((
                Self::parse(text, &format!("sweep {name_or_path}"))?,
                text.to_string(),
            ));
        }
        let path = Path::new(name_or_path);
        let text = fs::read_to_string(path).map_err(|e| {
            let names: Vec<_> = SHIPPED.iter().map(|(n, _)| *n).collect();
            format!("{name_or_path}: {e} (shipped sweeps: {})", names.join(", "))
        })?;
        Ok((Self::parse(&text, name_or_path)?, text))
    }

    /// Where the spec came from: `sweep NAME` for a shipped one, else its path.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// Parses and checks a spec; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, String> {
        let mut spec: Self = toml::from_str(text).map_err(|e| toml_error(origin, text, &e))?;
        spec.check().map_err(|e| format!("{origin}: {e}"))?;
        spec.origin = origin.to_string();
        Ok(spec)
    }

    fn check(&self) -> Result<(), String> {
        if self.suite != "native" && !suites::SUITES.contains(&self.suite.as_str()) {
            return Err(format!(
                "suite: unknown suite `{}` (d4rl, exorl, mt80, native)",
                self.suite
            ));
        }
        if self.tasks.is_empty() {
            return Err("tasks: no task".into());
        }
        if self.out.trim().is_empty() {
            return Err("out: an empty path (give the root of the run directories)".into());
        }
        if self.seeds == 0 {
            return Err("seeds: must be at least 1".into());
        }
        if self.agents.is_empty() {
            return Err("agents: no agent".into());
        }
        if self.multitask && !["mt80", "native"].contains(&self.suite.as_str()) {
            return Err(format!(
                "multitask: suite {} has no multitask agent (mt80, native)",
                self.suite
            ));
        }
        let mut seen = BTreeSet::new();
        for task in &self.tasks {
            if !seen.insert(task) {
                return Err(format!("tasks: `{task}` is listed twice"));
            }
            match self.suite.as_str() {
                "native" if !self.multitask => {
                    successrl_deep::env::describe(task).map_err(|e| format!("tasks: {e}"))?;
                }
                suite if self.multitask => {
                    TaskSet::parse(suite, task).map_err(|e| format!("tasks: {e}"))?;
                }
                suite => {
                    suites::find(suite, task).map_err(|e| format!("tasks: {e}"))?;
                }
            }
        }
        let (mut labels, mut names) = (BTreeSet::new(), BTreeSet::new());
        for (i, a) in self.agents.iter().enumerate() {
            let here = format!("agents[{i}] ({})", a.label);
            if a.label.trim().is_empty() {
                return Err(format!("agents[{i}].label: empty"));
            }
            if !labels.insert(&a.label) {
                return Err(format!("{here}.label: `{}` is used twice", a.label));
            }
            if !names.insert(&a.name) {
                return Err(format!("{here}.name: `{}` is used twice", a.name));
            }
            let safe = |c: char| c.is_ascii_alphanumeric() || "._-".contains(c);
            if a.name.is_empty() || !a.name.chars().all(safe) || a.name.starts_with('.') {
                return Err(format!(
                    "{here}.name: `{}` must be a directory name of letters, digits, `.`, `_`, `-`",
                    a.name
                ));
            }
            if !RULES.contains(&a.rule.as_str()) {
                return Err(format!(
                    "{here}.rule: unknown rule `{}` ({})",
                    a.rule,
                    RULES.join(", ")
                ));
            }
            if a.bins.is_some() && !matches!(a.rule.as_str(), "hl-gauss" | "c51" | "two-hot") {
                return Err(format!(
                    "{here}.bins: only hl-gauss, c51 and two-hot have bins"
                ));
            }
            if a.nu_floor.is_some() && a.rule != "psplus-beta" {
                return Err(format!("{here}.nu_floor: only psplus-beta has a ν floor"));
            }
            if a.seeds == Some(0) {
                return Err(format!("{here}.seeds: must be at least 1"));
            }
        }
        // Every run is composed and listed: a count no cluster runs is refused before the
        // enumeration, not left to run for hours (the paper's largest table has 130 runs).
        let runs = self.agents.iter().try_fold(0usize, |n, a| {
            let seeds = a.seeds.unwrap_or(self.seeds);
            n.checked_add(self.tasks.len().checked_mul(seeds)?)
        });
        match runs {
            Some(n) if n <= MAX_RUNS => Ok(()),
            _ => Err(format!(
                "seeds: {} tasks × the agents' seeds make more than {MAX_RUNS} runs (the most \
                 one sweep lists)",
                self.tasks.len()
            )),
        }
    }

    /// Every run, task by task, agent by agent, seed by seed, under `root` (default: the
    /// spec's `out`). Each run's command is checked by composing its config as `train`
    /// would, so a bad key fails here, naming the agent.
    pub fn runs(&self, root: Option<&Path>) -> Result<Vec<Run>, String> {
        let root = root.map_or_else(|| PathBuf::from(&self.out), Path::to_path_buf);
        let mut runs = Vec::new();
        for task in &self.tasks {
            for (index, a) in self.agents.iter().enumerate() {
                for seed in 0..a.seeds.unwrap_or(self.seeds) as u64 {
                    let out = root
                        .join(&self.suite)
                        .join(task)
                        .join(&a.name)
                        .join(format!("seed{seed}"));
                    let args = self.train_args(task, a, seed, &out);
                    let here = format!("{}: agents[{index}] ({})", self.origin, a.label);
                    let parsed = TrainArgs::try_parse_from(
                        std::iter::once("train".to_string()).chain(args.iter().cloned()),
                    )
                    .map_err(|e| format!("{here}: {}", first_line(&e.to_string())))?;
                    let config = compose(&parsed)
                        .map_err(|e| format!("{here}: {}", e.0))?
                        .config;
                    let total_steps = config.train.total_steps;
                    let command = std::iter::once("successrl train".to_string())
                        .chain(args.iter().map(|s| shell_quote(s)))
                        .collect::<Vec<_>>()
                        .join(" ");
                    runs.push(Run {
                        index: runs.len(),
                        suite: self.suite.clone(),
                        task: task.clone(),
                        agent: a.label.clone(),
                        seed,
                        out,
                        command,
                        agent_index: index,
                        args,
                        total_steps,
                    });
                }
            }
        }
        Ok(runs)
    }

    fn train_args(&self, task: &str, a: &AgentSpec, seed: u64, out: &Path) -> Vec<String> {
        let mut args = vec!["--rule".into(), a.rule.clone()];
        match (self.suite.as_str(), self.multitask) {
            ("native", false) => args.extend(["--env".into(), task.into()]),
            (suite, true) => args.extend([
                "--suite".into(),
                suite.into(),
                "--tasks".into(),
                task.into(),
            ]),
            (suite, false) => {
                args.extend(["--suite".into(), suite.into(), "--task".into(), task.into()])
            }
        }
        args.extend(["--preset".into(), self.preset.clone()]);
        if let Some(steps) = self.steps {
            args.extend(["--steps".into(), steps.to_string()]);
        }
        if let Some(data) = &self.data {
            let path = data.replace("{suite}", &self.suite).replace("{task}", task);
            args.extend(["--offline-data".into(), path]);
        }
        if let Some(backend) = &self.backend {
            args.extend(["--backend".into(), backend.clone()]);
        }
        args.extend([
            "--seed".into(),
            seed.to_string(),
            "--out".into(),
            out.display().to_string(),
        ]);
        if let Some(bins) = a.bins {
            args.push(format!("agent.bins={bins}"));
        }
        if let Some(nu) = a.nu_floor {
            args.push(format!("agent.nu_floor={nu:?}"));
        }
        args.extend(self.set.iter().chain(&a.set).cloned());
        args
    }
}

pub(crate) fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or("").trim_start_matches("error: ")
}

/// `s` as one word of a POSIX shell.
pub(crate) fn shell_quote(s: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c);
    if !s.is_empty() && s.chars().all(plain) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// Where a run stands, read from its directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    Missing,
    /// Has a checkpoint before the last step: `--resume` continues it.
    Unfinished,
    Finished,
}

/// A run is finished when it has a checkpoint and its `metrics.csv` ends with the
/// evaluation at the sweep's last step for it (the row the report scores); a sweep whose
/// `steps` grew resumes its runs to the new length.
pub fn state(run: &Run) -> State {
    if successrl_deep::checkpoint::latest(&run.out).is_none() {
        return State::Missing;
    }
    match last_metrics_step(&run.out.join(files::METRICS_CSV)) {
        Some(last) if last == run.total_steps => State::Finished,
        _ => State::Unfinished,
    }
}

pub(crate) fn last_metrics_step(path: &Path) -> Option<usize> {
    let mut reader = csv::Reader::from_path(path).ok()?;
    let column = reader.headers().ok()?.iter().position(|h| h == "step")?;
    reader
        .records()
        .filter_map(Result::ok)
        .last()?
        .get(column)?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(name: &str) -> usize {
        Spec::load(name).unwrap().0.runs(None).unwrap().len()
    }

    /// Section 5 / Appendix A.1: D4RL 5 tasks × (5 agents × 4 seeds + 2 β-KL × 3 seeds),
    /// ExORL 3 tasks × 6 agents × 4 seeds, MT80 5 agents × 1 seed.
    #[test]
    fn the_paper_sweeps_have_the_papers_run_counts() {
        assert_eq!(count("paper-d4rl"), 130);
        assert_eq!(count("paper-exorl"), 72);
        assert_eq!(count("paper-mt80"), 5);
        assert_eq!(count("embedded"), 21);
        assert_eq!(count("pendulum-reward-scale"), 90);
        assert_eq!(count("pendulum-multitask"), 33);
    }

    /// A native multitask spec runs one `--suite native --tasks` agent per rule and seed.
    #[test]
    fn a_native_multitask_sweep_trains_one_agent_on_the_set() {
        let (spec, _) = Spec::load("pendulum-multitask").unwrap();
        let runs = spec.runs(None).unwrap();
        let set = &spec.tasks[0];
        assert_eq!(set.split(',').count(), 4);
        for r in &runs {
            let want = format!("--suite native --tasks {set} --preset pendulum");
            assert!(r.command.contains(&want), "{}", r.command);
            assert!(
                r.command.contains("train.calibration_episodes=5"),
                "{}",
                r.command
            );
        }
        // Every rule in both arms of the control: raw rewards and the per-task map.
        for arm in ["union", "per-task"] {
            let key = format!("agent.task_bounds={arm}");
            let arm_runs: Vec<&Run> = runs.iter().filter(|r| r.args.contains(&key)).collect();
            // TD runs the per-task arm twice: into the union's range and a unit one.
            assert_eq!(
                arm_runs.len(),
                if arm == "union" { 15 } else { 18 },
                "{arm}"
            );
            for rule in ["td", "hl-gauss", "c51", "two-hot", "psplus"] {
                let with = |r: &&&Run| r.args[..2] == ["--rule", rule];
                let runs = if arm == "per-task" && rule == "td" {
                    6
                } else {
                    3
                };
                assert_eq!(arm_runs.iter().filter(with).count(), runs, "{arm} {rule}");
            }
        }
        let bad = "suite = \"native\"\nmultitask = true\ntasks = [\"pendulum\"]\n\
                   preset = \"pendulum\"\nseeds = 1\nout = \"r\"\n\
                   [[agents]]\nlabel = \"TD\"\nname = \"td\"\nrule = \"td\"\n";
        let e = Spec::parse(bad, "x.toml").unwrap_err();
        assert!(e.contains("at least two"), "{e}");
    }

    /// The column labels are exactly the paper's (Tables 4–6), in its order.
    #[test]
    fn the_paper_sweeps_carry_the_papers_agent_labels() {
        for (sweep, suite) in [
            ("paper-d4rl", "d4rl"),
            ("paper-exorl", "exorl"),
            ("paper-mt80", "mt80"),
        ] {
            let spec = Spec::load(sweep).unwrap().0;
            let labels: Vec<&str> = spec.agents.iter().map(|a| a.label.as_str()).collect();
            let table = crate::report::paper::table(suite).unwrap().unwrap();
            let paper: Vec<&str> = table
                .agents
                .iter()
                .map(String::as_str)
                .filter(|l| !l.ends_with('†'))
                .collect();
            assert_eq!(labels, paper, "{sweep}");
        }
    }

    #[test]
    fn a_run_has_the_train_command_of_its_agent() {
        let runs = Spec::load("paper-d4rl").unwrap().0.runs(None).unwrap();
        let r = runs
            .iter()
            .find(|r| r.agent == "Ps⁺ β-KL (ν=4)" && r.task == "pen" && r.seed == 2)
            .unwrap();
        assert_eq!(
            r.command,
            "successrl train --rule psplus-beta --suite d4rl --task pen --preset d4rl \
             --steps 2000000 --offline-data data/d4rl/pen --seed 2 --out runs/paper-d4rl/d4rl/pen/psplus-beta-nu4/seed2 \
             agent.nu_floor=4.0"
        );
        assert!(!runs.iter().any(|r| r.agent.contains("β-KL") && r.seed == 3));
        let root = Path::new("/tmp/x");
        let moved = Spec::load("paper-d4rl")
            .unwrap()
            .0
            .runs(Some(root))
            .unwrap();
        assert!(moved.iter().all(|r| r.out.starts_with(root)));
    }

    #[test]
    fn bad_specs_name_the_key() {
        let good = "suite = \"d4rl\"\ntasks = [\"pen\"]\npreset = \"d4rl\"\nseeds = 1\n\
                    out = \"runs/x\"\ndata = \"data/{suite}/{task}\"\n";
        let agent = |extra: &str| {
            format!("[[agents]]\nlabel = \"TD\"\nname = \"td\"\nrule = \"td\"\n{extra}")
        };
        let ok = format!("{good}{}", agent(""));
        assert_eq!(
            Spec::parse(&ok, "s.toml")
                .unwrap()
                .runs(None)
                .unwrap()
                .len(),
            1
        );
        // A count no sweep runs is refused at once, before any run is composed.
        let huge = ok.replace("seeds = 1", "seeds = 1000000000000");
        let e = Spec::parse(&huge, "s.toml").unwrap_err();
        assert!(
            e.contains("seeds") && e.contains(&MAX_RUNS.to_string()),
            "{e}"
        );
        let cases = [
            (format!("{good}colour = 1\n{}", agent("")), "colour"),
            (format!("{good}{}", agent("bins = 51\n")), "bins"),
            (format!("{good}{}", agent("seeds = 0\n")), "seeds"),
            (format!("{good}{}{}", agent(""), agent("")), "label"),
            (
                format!("{good}{}", agent("").replace("\"td\"\n", "\"tdx\"\n")),
                "rule",
            ),
            (ok.replace("seeds = 1", "seeds = 0"), "seeds"),
            (ok.replace("[\"pen\"]", "[\"pen\", \"walker\"]"), "walker"),
            (ok.replace("[\"pen\"]", "[]"), "tasks"),
            (ok.replace("d4rl\"\ntasks", "atari\"\ntasks"), "atari"),
            (ok.replace("name = \"td\"", "name = \"../td\""), "name"),
            (good.to_string(), "agents"),
        ];
        for (text, key) in cases {
            let e = Spec::parse(&text, "s.toml").unwrap_err();
            assert!(e.starts_with("s.toml: ") && e.contains(key), "{key}: {e}");
            assert!(!e.contains('\n'), "one line: {e}");
        }
        let e = Spec::parse(
            &format!("{good}{}", agent("set = [\"agent.batch=3\"]\n")),
            "s.toml",
        )
        .unwrap()
        .runs(None)
        .unwrap_err();
        assert!(
            e.starts_with("s.toml: agents[0] (TD)") && e.contains("batch"),
            "{e}"
        );
    }

    #[test]
    fn shell_words_are_quoted_only_when_needed() {
        assert_eq!(shell_quote("runs/a-b_c.d"), "runs/a-b_c.d");
        assert_eq!(shell_quote("my runs"), "'my runs'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
