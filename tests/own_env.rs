//! A user's own environment (`--env gymnasium:ID` with `--env-module`, `--env
//! python:MODULE:CLASS`) trained through the simulator bridge by a copy of the binary laid
//! out as an install (`PREFIX/bin/successrl` beside `PREFIX/share/successrl/`), run from a
//! folder outside the source tree; the refusals of a missing or incomplete install, and a
//! reward outside the declared range (stopped, or clipped and counted).

mod common;
use common::{copy_dir, stderr, stdout};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A 1-D point mass driven towards 0: observation (x, v), one action in [−2, 2], reward
/// −min(|x|, 1) ∈ [−1, 0]; registered as PointMass-v0 with a 20-step TimeLimit. With
/// `POINT_RESETS` each reset appends its process id to that file; with `POINT_SLOW` a step
/// takes that many seconds more.
const POINT_ENV: &str = r#"
import os
import time

import gymnasium as gym
import numpy as np


class PointMass(gym.Env):
    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        if "POINT_RESETS" in os.environ:
            with open(os.environ["POINT_RESETS"], "a") as log:
                log.write(f"{os.getpid()}\n")
        self.x, self.v = float(self.np_random.uniform(-1, 1)), 0.0
        return np.array([self.x, self.v], np.float32), {}

    def step(self, action):
        assert -2.0 <= float(action[0]) <= 2.0
        if "POINT_SLOW" in os.environ:
            time.sleep(float(os.environ["POINT_SLOW"]))
        self.v = 0.9 * self.v + 0.05 * float(action[0])
        self.x += self.v
        reward = -min(abs(self.x), 1.0)
        return np.array([self.x, self.v], np.float32), reward, False, False, {}


gym.register("PointMass-v0", entry_point=PointMass, max_episode_steps=20)
"#;

const SMALL: &str = "[agent]\nbatch_size = 32\nactor = { width = 16, depth = 2 }\n\
critic = { width = 16, depth = 2 }\n[train]\nrandom_steps = 100\neval_every = 100\n\
eval_episodes = 2\ncheckpoint_every = 100\n";

/// The source tree's simulator venv (made by `make setup`).
fn venv() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv-sim")
}

/// `PREFIX/bin/successrl` and `PREFIX/share/successrl/{python/successrl_sim, venv}` as
/// `make install` writes them; the venv is a link to the tree's (no pip install here).
fn install(prefix: &Path, with_venv: bool) -> PathBuf {
    let bin = prefix.join("bin/successrl");
    std::fs::create_dir_all(bin.parent().unwrap()).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_successrl"), &bin).unwrap();
    let share = prefix.join("share/successrl");
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("deep/python/successrl_sim"),
        &share.join("python/successrl_sim"),
    );
    if with_venv {
        std::os::unix::fs::symlink(venv(), share.join("venv")).unwrap();
    }
    bin
}

/// Runs `bin` in `cwd` with none of the search's variables set.
fn run(bin: &Path, cwd: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .current_dir(cwd)
        .env_remove("SUCCESSRL_HOME")
        .env_remove("SUCCESSRL_PYTHON")
        .env_remove("PYTHONPATH");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("the binary runs")
}

fn train_args<'a>(env: &'a str, steps: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "train",
        "--rule",
        "psplus",
        "--env",
        env,
        "--steps",
        steps,
        "--config",
        "small.toml",
        "--out",
        "run",
    ];
    args.extend_from_slice(extra);
    args
}

/// A work folder outside the tree with the env module and the small config.
fn work(root: &Path) -> PathBuf {
    let dir = root.join("work");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("point_env.py"), POINT_ENV).unwrap();
    std::fs::write(dir.join("small.toml"), SMALL).unwrap();
    dir
}

fn metrics(run: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

fn column(rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let i = rows[0].iter().position(|h| h == name).unwrap();
    rows[1..].iter().map(|r| r[i].parse().unwrap()).collect()
}

fn one_error_line(o: &Output) -> String {
    assert_eq!(o.status.code(), Some(2), "{}", stderr(o));
    let err = stderr(o);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    lines[0].to_string()
}

#[test]
fn an_installed_copy_trains_on_a_registered_gymnasium_id_and_a_class() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = install(&tmp.path().join("prefix"), true);
    let dir = work(tmp.path());
    let args = train_args(
        "gymnasium:PointMass-v0",
        "300",
        &["--env-module", "point_env", "--reward-range=-1,0"],
    );
    let o = run(&bin, &dir, &args, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("300 steps; final eval return"),
        "{}",
        stdout(&o)
    );
    let rows = metrics(&dir.join("run"));
    assert_eq!(rows.len(), 4, "{rows:?}");
    // 20 steps of rewards in [−1, 0]; none needed clipping.
    for r in column(&rows, "eval_return") {
        assert!((-20.0..=0.0).contains(&r), "{r}");
    }
    assert!(column(&rows, "clipped_rewards").iter().all(|c| *c == 0.0));
    assert!(column(&rows, "critic_loss").iter().all(|c| c.is_finite()));
    let run_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/run.json")).unwrap()).unwrap();
    assert_eq!(run_json["env"], "gymnasium:PointMass-v0");
    assert_eq!(run_json["env_module"], "point_env");
    assert_eq!(run_json["reward_range"], serde_json::json!([-1.0, 0.0]));

    // Resuming with the same options continues; with others it is refused.
    let more = train_args(
        "gymnasium:PointMass-v0",
        "400",
        &[
            "--env-module",
            "point_env",
            "--reward-range=-1,0",
            "--resume",
        ],
    );
    let o = run(&bin, &dir, &more, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(metrics(&dir.join("run")).len(), 5);
    let other = train_args(
        "gymnasium:PointMass-v0",
        "500",
        &[
            "--env-module",
            "point_env",
            "--reward-range=-2,0",
            "--resume",
        ],
    );
    let config = std::fs::read_to_string(dir.join("run/config.toml")).unwrap();
    let e = one_error_line(&run(&bin, &dir, &other, &[]));
    assert!(e.contains("run.json") && e.contains("env options"), "{e}");
    // Refused before anything is rewritten: the run keeps its length of 400 steps.
    assert_eq!(
        std::fs::read_to_string(dir.join("run/config.toml")).unwrap(),
        config
    );
    // The run's files alone name its environment and options.
    let o = run(
        &bin,
        &dir,
        &["train", "--resume", "--out", "run", "--steps", "500"],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(metrics(&dir.join("run")).len(), 6);

    // The class itself, found through PYTHONPATH (the module is not in the working
    // folder), with the episode length it does not declare.
    let elsewhere = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    std::fs::write(elsewhere.join("small.toml"), SMALL).unwrap();
    let args = train_args(
        "python:point_env:PointMass",
        "150",
        &["--reward-range=-1,0", "--episode-steps", "20"],
    );
    let path = dir.display().to_string();
    let o = run(&bin, &elsewhere, &args, &[("PYTHONPATH", &path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = metrics(&elsewhere.join("run"));
    assert_eq!(rows.len(), 3, "{rows:?}");
    let returns = column(&rows, "eval_return");
    assert!(
        returns.iter().all(|r| (-20.0..=0.0).contains(r)),
        "{returns:?}"
    );
    // Without --episode-steps the class states no length: refused, naming the flag.
    let args = train_args(
        "python:point_env:PointMass",
        "150",
        &["--reward-range=-1,0"],
    );
    let e = one_error_line(&run(&bin, &elsewhere, &args, &[("PYTHONPATH", &path)]));
    assert!(e.contains("--episode-steps"), "{e}");
}

/// Rewards outside `--reward-range` are handled as for the registry's tasks: the run
/// stops naming the value, or with train.clip_rewards they are clipped and counted.
#[test]
fn a_reward_outside_the_declared_range_stops_or_is_clipped() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = work(tmp.path());
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_successrl"));
    let module = ["--env-module", "point_env", "--reward-range=-0.01,0"];
    let o = run(
        &bin,
        &dir,
        &train_args("gymnasium:PointMass-v0", "120", &module),
        &[],
    );
    let e = one_error_line(&o);
    assert!(
        e.contains("outside the task's range") && e.contains("clip_rewards"),
        "{e}"
    );
    let mut args = train_args("gymnasium:PointMass-v0", "120", &module);
    args.push("train.clip_rewards=true");
    std::fs::remove_dir_all(dir.join("run")).unwrap();
    let o = run(&bin, &dir, &args, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let clipped = column(&metrics(&dir.join("run")), "clipped_rewards");
    assert!(clipped.iter().any(|c| *c > 0.0), "{clipped:?}");
}

/// The install beside the executable is searched before the build's source tree: an
/// incomplete one is an error naming what it lacks (the tree would have worked), and so
/// is a SUCCESSRL_HOME without the layout.
#[test]
fn a_missing_or_incomplete_install_is_one_line_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = install(&tmp.path().join("prefix"), false);
    let dir = work(tmp.path());
    let args = train_args(
        "gymnasium:PointMass-v0",
        "10",
        &["--env-module", "point_env", "--reward-range=-1,0"],
    );
    let e = one_error_line(&run(&bin, &dir, &args, &[]));
    assert!(
        e.contains("beside the executable") && e.contains("venv/bin/python"),
        "{e}"
    );
    let empty = tmp.path().join("empty-home");
    std::fs::create_dir_all(&empty).unwrap();
    let home = empty.display().to_string();
    let e = one_error_line(&run(&bin, &dir, &args, &[("SUCCESSRL_HOME", &home)]));
    assert!(e.contains("SUCCESSRL_HOME") && e.contains(&home), "{e}");
    assert!(e.contains("python/successrl_sim"), "{e}");
    // SUCCESSRL_HOME pointing at a complete layout wins over the incomplete one.
    let good = tmp.path().join("good");
    install(&good, true);
    let home = good.join("share/successrl").display().to_string();
    let o = run(&bin, &dir, &args, &[("SUCCESSRL_HOME", &home)]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A stop request during an evaluation ends it mid-episode (a slow simulator's episode can
/// take hours): the run checkpoints the step it is on with the evaluation pending, exits
/// 128 + SIGTERM, and the resume runs that evaluation first, ending bit-identical to a run
/// never stopped.
#[test]
fn a_stop_request_ends_an_evaluation_mid_episode_and_the_resume_runs_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = work(tmp.path());
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_successrl"));
    // Evaluations at steps 100 and 200 of two 100-step episodes each; the training episode
    // ends at step 100 too (the class exports no state, so a resume starts an episode).
    let args = |out: &'static str| {
        let mut a = train_args(
            "python:point_env:PointMass",
            "200",
            &["--reward-range=-1,0", "--episode-steps", "100"],
        );
        let at = a.iter().position(|x| *x == "run").unwrap();
        a[at] = out;
        a
    };
    let o = run(&bin, &dir, &args("reference"), &[("PYTHONPATH", ".")]);
    assert!(o.status.success(), "{}", stderr(&o));

    // The evaluation's simulator is the second process to reset: its first reset starts
    // the evaluation at step 100, which then takes three seconds at least (a margin for a
    // loaded machine between seeing the reset and signalling).
    let resets = dir.join("resets.log");
    let mut child = Command::new(&bin);
    child
        .args(args("run"))
        .current_dir(&dir)
        .env("PYTHONPATH", ".")
        .env("POINT_SLOW", "0.03")
        .env("POINT_RESETS", &resets)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let child = child.spawn().unwrap();
    let start = std::time::Instant::now();
    let processes = || {
        let text = std::fs::read_to_string(&resets).unwrap_or_default();
        text.lines()
            .collect::<std::collections::BTreeSet<_>>()
            .len()
    };
    while processes() < 2 {
        assert!(start.elapsed().as_secs() < 120, "no evaluation started");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // SAFETY: a signal to our own child, which has not been waited for.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(128 + libc::SIGTERM), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("stopped by SIGTERM at step 100"),
        "{}",
        stdout(&o)
    );
    let latest = successrl_deep::checkpoint::latest(&dir.join("run")).unwrap();
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(latest.join("state.json")).unwrap()).unwrap();
    assert_eq!(state["step"], 100);
    assert_eq!(state["eval_pending"], true);
    assert_eq!(state["evals"], 0);
    assert!(
        !dir.join("run/metrics.csv").exists(),
        "no evaluation row yet"
    );

    let o = run(
        &bin,
        &dir,
        &["train", "--resume", "--out", "run"],
        &[("PYTHONPATH", ".")],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let (metrics, tensors) = common::reproducible_record(&dir.join("run"));
    let reference = common::reproducible_record(&dir.join("reference"));
    assert_eq!(metrics, reference.0);
    assert!(
        tensors == reference.1,
        "the weights differ from the reference's"
    );
}
