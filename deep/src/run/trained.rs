//! A finished (or stopped) run read back: its trained agent, the environment it trained
//! on, and what a calibration rolls out ([`crate::calibration`]).

use super::dir::{files, read_config, read_state};
use crate::agent::Agent;
use crate::calibration::{Loaded, TaskEnv};
use crate::checkpoint::{self, read_tensors};
use crate::env::{self, EnvOptions};
use crate::task_set::TaskSet;
use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::Path;

/// The trained agent of a run directory (its latest checkpoint) and the env it was
/// trained on, e.g. as the behaviour policy of `successrl data collect`.
pub fn load_agent(run_dir: &Path, device: &Device) -> Result<(Agent, String), String> {
    let dir = checkpoint::find(run_dir)?
        .ok_or_else(|| format!("{}: no checkpoint (not a training run?)", run_dir.display()))?;
    let state = read_state(&dir)?;
    let (cfg, _) = read_config(run_dir)?;
    let spec = env::describe_with(&state.env, &run_env_options(run_dir)?)?;
    let agent = restored_agent(&dir, &cfg, &spec, &[spec.action_dim], &state, device)?;
    Ok((agent, state.env))
}

/// The agent of `cfg` for `spec` (and its tasks' action widths) with the checkpoint `dir`'s
/// tensors; a mismatch names `tensors.bin`.
fn restored_agent(
    dir: &Path,
    cfg: &crate::config::Config,
    spec: &env::EnvSpec,
    action_dims: &[usize],
    state: &super::state::LoopState,
    device: &Device,
) -> Result<Agent, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = Agent::new(&cfg.agent, spec, action_dims, device, &mut rng)?;
    let tensors = dir.join(files::TENSORS);
    agent
        .restore(read_tensors(&tensors)?, state.adam_steps)
        .map_err(|e| format!("{}: {e}", tensors.display()))?;
    Ok(agent)
}

/// The environment options of the run in `run_dir`, from its `run.json`
/// ([`EnvOptions::from_run_json`]).
pub fn run_env_options(run_dir: &Path) -> Result<EnvOptions, String> {
    let path = run_dir.join(files::RUN_JSON);
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let run: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    EnvOptions::from_run_json(&run).map_err(|e| format!("{}: {e}", path.display()))
}

/// The latest checkpoint of the run in `run_dir` as a calibration's subject: a
/// single-task run (any environment) or a multitask one (run.json names its tasks), each
/// task read in the bounds the run posed it in ([`super::hooks::calibration_tasks`]).
pub fn load(run_dir: &Path, device: &Device) -> Result<Loaded, String> {
    let none = || format!("{}: no checkpoint (not a training run?)", run_dir.display());
    let dir = checkpoint::find(run_dir)?.ok_or_else(none)?;
    let state = read_state(&dir)?;
    let path = run_dir.join(files::RUN_JSON);
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let run: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    if run["env"] != state.env.as_str() {
        return Err(format!(
            "{}: names env {}, but the checkpoint in {} is of {}",
            path.display(),
            run["env"],
            dir.display(),
            state.env
        ));
    }
    let Some(names) = run.get("tasks") else {
        let (agent, env_name) = load_agent(run_dir, device)?;
        let options = run_env_options(run_dir)?;
        let spec = env::describe_with(&env_name, &options)?;
        return Ok(Loaded {
            agent,
            step: state.step,
            obs_width: spec.obs_dim,
            tasks: vec![TaskEnv {
                name: env_name.clone(),
                options,
                action_dim: spec.action_dim,
                own: None,
            }],
            env: env_name,
        });
    };
    let named = |e: String| format!("{}: tasks: {e}", path.display());
    let names: Vec<String> =
        serde_json::from_value(names.clone()).map_err(|e| named(e.to_string()))?;
    let suite = state
        .env
        .split_once('/')
        .map_or(state.env.as_str(), |(s, _)| s);
    let set = TaskSet::parse(suite, &names.join(",")).map_err(named)?;
    let (cfg, config) = read_config(run_dir)?;
    let bounds = TaskSet::stored_bounds(cfg.agent.task_bounds, cfg.train.protocol, cfg.agent.rule);
    let spec = set
        .posed_spec(&cfg.agent, bounds)
        .map_err(|e| format!("{}: {e}", config.display()))?;
    let agent = restored_agent(&dir, &cfg, &spec, &set.action_dims(), &state, device)?;
    let tasks = super::hooks::calibration_tasks(&set, bounds, spec.reward_range);
    Ok(Loaded {
        agent,
        env: state.env,
        step: state.step,
        obs_width: spec.obs_dim,
        tasks,
    })
}
