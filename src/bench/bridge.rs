//! `successrl bench bridge`: environment steps per second through the simulator bridge
//! (Rust parent, Python child, binary pipe) against stepping the same task in-process in
//! Python (`benches/step_inprocess.py`), alternated in the same run.

use super::median;
use crate::error::{CliError, CliResult};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::process::{Command, ExitCode};
use std::time::Instant;
use successrl_deep::env::Environment;
use successrl_deep::env::bridge::{Bridge, BridgeOptions};
use successrl_deep::env::suites;

#[derive(Args)]
pub struct BridgeBench {
    /// Tasks as suite/task, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "d4rl/halfcheetah,mt80/mw-push"
    )]
    tasks: Vec<String>,
    /// Timed steps per measurement.
    #[arg(long, default_value_t = 10_000)]
    steps: usize,
    /// Measurements per side, alternated (the median is reported).
    #[arg(long, default_value_t = 3)]
    reps: usize,
}

#[derive(Deserialize)]
struct InProcess {
    steps_per_second: f64,
}

fn through_bridge(
    task: &suites::Task,
    options: &BridgeOptions,
    steps: usize,
) -> Result<f64, String> {
    let mut env = Bridge::start(task, options)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let actions: Vec<Vec<f32>> = (0..steps + 100)
        .map(|_| {
            (0..task.action_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect()
        })
        .collect();
    env.reset(0)?;
    for a in &actions[..100] {
        env.step(a)?; // warm-up
    }
    env.reset(1)?;
    let mut episode = 2;
    let start = Instant::now();
    for a in &actions[100..] {
        let s = env.step(a)?;
        if s.terminated || s.truncated {
            env.reset(episode)?;
            episode += 1;
        }
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

fn in_process(task: &suites::Task, options: &BridgeOptions, steps: usize) -> Result<f64, String> {
    let out = Command::new(&options.python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/benches/step_inprocess.py"
        ))
        .args(["--source", &task.source, "--name", &task.id])
        .args(["--episode-steps", &task.episode_steps.to_string()])
        .args(["--action-repeat", &task.action_repeat.to_string()])
        .args(["--steps", &steps.to_string()])
        .env("PYTHONPATH", &options.package_dir)
        .output()
        .map_err(|e| format!("{}: {e}", options.python.display()))?;
    if !out.status.success() {
        return Err(format!(
            "benches/step_inprocess.py failed for {}:\n{}",
            task.env_name(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let line = String::from_utf8_lossy(&out.stdout);
    let parsed: InProcess = serde_json::from_str(line.trim())
        .map_err(|e| format!("benches/step_inprocess.py printed {line:?}: {e}"))?;
    Ok(parsed.steps_per_second)
}

pub fn run(args: &BridgeBench) -> CliResult {
    if args.steps == 0 || args.reps == 0 {
        return Err(CliError::new("--steps and --reps must be at least 1"));
    }
    for name in &args.tasks {
        let (suite, task) = name
            .split_once('/')
            .ok_or_else(|| CliError::new(format!("--tasks: `{name}` is not suite/task")))?;
        suites::find(suite, task).map_err(CliError)?;
    }
    let options = BridgeOptions::from_env().map_err(CliError)?;
    println!(
        "| task | in-process Python steps/s | bridge steps/s | bridge overhead |\n|---|---|---|---|"
    );
    for name in &args.tasks {
        let (suite, task) = name
            .split_once('/')
            .ok_or_else(|| CliError::new(format!("--tasks: `{name}` is not suite/task")))?;
        let task = suites::find(suite, task).map_err(CliError)?;
        let (mut py, mut bridge) = (Vec::new(), Vec::new());
        for _ in 0..args.reps {
            py.push(in_process(&task, &options, args.steps).map_err(CliError)?);
            bridge.push(through_bridge(&task, &options, args.steps).map_err(CliError)?);
        }
        let (py, bridge) = (median(py), median(bridge));
        println!(
            "| {name} | {py:.0} | {bridge:.0} | {:+.1}% |",
            100.0 * (py / bridge - 1.0)
        );
    }
    Ok(ExitCode::SUCCESS)
}
