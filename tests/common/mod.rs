//! Helpers shared by the CLI test crates.
// Each test crate compiles this module and uses a subset of it.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Runs the built `successrl` binary.
pub fn successrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A small, fast training config (tiny networks, evaluations and checkpoints every 100
/// steps) for runs that test the machinery, not learning.
pub const SMALL: &str = "[agent]\nbatch_size = 32\nactor = { width = 16, depth = 3 }\n\
critic = { width = 16, depth = 3 }\n[train]\nrandom_steps = 100\neval_every = 100\n\
eval_episodes = 1\ncheckpoint_every = 100\n";

/// `successrl train --rule RULE --steps STEPS` with [`SMALL`] into `dir/name`, with
/// `extra` flags.
pub fn train_small(dir: &Path, name: &str, rule: &str, steps: &str, extra: &[&str]) -> Output {
    let config = dir.join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    let out = dir.join(name);
    let mut args = vec![
        "train",
        "--rule",
        rule,
        "--steps",
        steps,
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    successrl(&args)
}

/// What a run reproduces bit for bit: its metrics without the wall clock (the last
/// column) and its weights.
pub fn reproducible_record(out: &Path) -> (Vec<String>, Vec<u8>) {
    let metrics = std::fs::read_to_string(out.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect();
    (
        metrics,
        std::fs::read(out.join("checkpoint/tensors.bin")).unwrap(),
    )
}

/// A recursive copy of a directory.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// A Pendulum run directory as `successrl train` leaves it, written by hand (the
/// `pendulum` preset with `rule` and `agent.learning_rate = lr`; `returns` are the
/// `eval_return` of evaluations at steps 1000, 2000, …): what `report` and `plot runs`
/// read (`config.toml`, `run.json`, `metrics.csv`), in milliseconds instead of a training.
pub fn synthetic_run(dir: &Path, rule: &str, lr: &str, seed: u64, returns: &[f64]) {
    std::fs::create_dir_all(dir).unwrap();
    let steps = 1000 * returns.len();
    let config = include_str!("../../configs/deep/pendulum.toml")
        .replace("rule = \"psplus\"", &format!("rule = \"{rule}\""))
        .replace("learning_rate = 3e-4", &format!("learning_rate = {lr}"))
        .replace("total_steps = 10_000", &format!("total_steps = {steps}"));
    assert!(config.contains(&format!("learning_rate = {lr}")));
    std::fs::write(dir.join("config.toml"), config).unwrap();
    let run = format!("{{\"env\":\"pendulum\",\"seed\":{seed}}}\n");
    std::fs::write(dir.join("run.json"), run).unwrap();
    let mut metrics = String::from(
        "step,phase,eval_return,eval_return_std,eval_success,train_return,critic_loss\n",
    );
    for (k, r) in returns.iter().enumerate() {
        let loss = 1.0 / (k + 1) as f64;
        metrics += &format!("{},online,{r},10,0,{r},{loss}\n", 1000 * (k + 1));
    }
    std::fs::write(dir.join("metrics.csv"), metrics).unwrap();
}
