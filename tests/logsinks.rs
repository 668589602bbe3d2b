//! `successrl train --wandb` / `--no-tensorboard` end to end: the W&B sidecar (its fake
//! sink, `SUCCESSRL_WANDB_FAKE`) gets the init line and one line per metrics row; a
//! sidecar that dies at once (with the CLI's default `SIGPIPE` action) costs one warning
//! and the run finishes; `--no-tensorboard` writes no event files.

mod common;
use common::stderr;
use std::path::Path;
use std::process::{Command, Output};

const SMALL: &str = "[agent]\nbatch_size = 16\nactor = { width = 8, depth = 2 }\n\
critic = { width = 8, depth = 2 }\n[train]\nrandom_steps = 40\neval_every = 20\n\
eval_episodes = 1\ncheckpoint_every = 20\n";

fn train(dir: &Path, extra: &[&str], env: &[(&str, &str)]) -> Output {
    let config = dir.join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    let out = dir.join("run");
    let mut c = Command::new(env!("CARGO_BIN_EXE_successrl"));
    c.args(["train", "--rule", "td", "--steps", "60", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(extra);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

#[test]
fn wandb_sidecar_gets_the_run_rows() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("fake.jsonl");
    let o = train(
        dir.path(),
        &["--wandb"],
        &[("SUCCESSRL_WANDB_FAKE", fake.to_str().unwrap())],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&fake)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "{lines:?}");
    let init = &lines[0]["init"];
    assert_eq!(init["name"], "pendulum-td-seed0");
    assert_eq!(init["config"]["agent"]["rule"], "td");
    let id = std::fs::read_to_string(dir.path().join("run/wandb-id")).unwrap();
    assert_eq!(init["id"], id.trim());
    let steps: Vec<u64> = lines[1..]
        .iter()
        .map(|l| l["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [20, 40, 60]);
    assert!(lines[3]["log"]["eval/return"].is_f64(), "{}", lines[3]);
    assert!(
        lines[3]["log"]["train/critic_loss"].is_f64(),
        "{}",
        lines[3]
    );
    // TensorBoard is on by default.
    assert!(dir.path().join("run/tb").read_dir().unwrap().count() == 1);
}

#[test]
fn a_dead_wandb_sidecar_costs_one_warning() {
    let dir = tempfile::tempdir().unwrap();
    // `false` exits at once without reading a line.
    let o = train(
        dir.path(),
        &["--wandb", "--no-tensorboard"],
        &[("SUCCESSRL_PYTHON", "/bin/false")],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.matches("warning").count(), 1, "{err}");
    assert!(err.contains("W&B sidecar stopped"), "{err}");
    let csv = std::fs::read_to_string(dir.path().join("run/metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4);
    assert!(!dir.path().join("run/tb").exists());
}
