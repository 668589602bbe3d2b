//! Helpers shared by the deep crate's tests (run directories, metrics files).
// Each test crate compiles this module and uses a subset of it.
#![allow(dead_code)]

use burn::tensor::Device;
use std::fs;
use std::path::Path;
use successrl_deep::config::Config;
use successrl_deep::nets::MlpShape;
use successrl_deep::train::RunSpec;

/// A tiny TD run on the native Pendulum (8-wide networks, batch 16): `total` steps of
/// which `random` are random, evaluated and checkpointed every `every`.
pub fn tiny_spec(out: &Path, total: usize, random: usize, every: usize, seed: u64) -> RunSpec {
    let mut config = Config::preset("pendulum").unwrap();
    config.agent.rule = "td".parse().unwrap();
    config.agent.batch_size = 16;
    let shape = MlpShape::residual(8, 2);
    config.agent.actor = shape;
    config.agent.critic = shape;
    let t = &mut config.train;
    t.total_steps = total;
    t.random_steps = random;
    t.eval_every = every;
    t.eval_episodes = 1;
    t.checkpoint_every = every;
    RunSpec {
        config,
        env: "pendulum".into(),
        env_options: Default::default(),
        seed,
        out: out.to_path_buf(),
        device: Device::flex(),
        stop_after: None,
    }
}

/// A recursive copy of a directory.
pub fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for entry in fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// A CSV file's rows after its header, split on commas (the metrics files hold no quoted
/// fields).
pub fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}
