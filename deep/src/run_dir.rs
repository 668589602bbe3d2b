//! A run directory's files: its fresh start and resume, the checkpoint it saves, the
//! metrics it appends (and drops on resume), `config.toml`, and `failure.txt` when it
//! stops. Every file is replaced whole ([`durable::replace`]), so a kill leaves each one
//! as it was before or after a write, never torn; [`crate::lock::RunLock`] keeps a
//! second process out.

use crate::agent::Agent;
use crate::checkpoint::{self, write_tensors};
use crate::config::Config;
use crate::durable::{self, Site};
use crate::env::EnvOptions;
use crate::export::{self, ACTOR_FILE};
use crate::replay::Replay;
use crate::train::{EvalRow, LoopState};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// The latest checkpoint of the run in `out` and its loop state, which must be of `env`
/// (with the `env_options` its run.json names) and `seed` with the agent of `cfg`; the
/// run's `config.toml` then records `cfg` (its `[train]` keys may change on resume, e.g. a
/// longer total_steps, and `report` scores the run at its new last step). Every check
/// comes before a file is rewritten, so a refused resume leaves the run as it was.
pub(crate) fn resume_from(
    out: &Path,
    env: &str,
    env_options: &EnvOptions,
    seed: u64,
    cfg: &Config,
) -> Result<(PathBuf, LoopState), String> {
    let dir = checkpoint::find(out)?.ok_or_else(|| {
        format!(
            "{}: no checkpoint to resume from (the run stopped before its first one was \
             complete; start it again without --resume)",
            out.display()
        )
    })?;
    let state = read_state(&dir)?;
    if state.step > cfg.train.total_steps {
        return Err(format!(
            "{}: step {} is beyond the run's length {}",
            dir.join("state.json").display(),
            state.step,
            cfg.train.total_steps
        ));
    }
    // run.json names the run for `report`; a damaged or different one is not resumed into.
    let run_json = out.join("run.json");
    let named: serde_json::Value = fs::read_to_string(&run_json)
        .map_err(|e| format!("{}: {e}", run_json.display()))
        .and_then(|t| {
            serde_json::from_str(&t).map_err(|e| format!("{}: {e}", run_json.display()))
        })?;
    if named["env"] != env || named["seed"] != seed {
        return Err(format!(
            "{}: names env {} seed {}, but the run is env {env} seed {seed}",
            run_json.display(),
            named["env"],
            named["seed"]
        ));
    }
    let started_with =
        EnvOptions::from_run_json(&named).map_err(|e| format!("{}: {e}", run_json.display()))?;
    if &started_with != env_options {
        return Err(format!(
            "{}: the run was started with env options {}, asked for {}",
            run_json.display(),
            serde_json::json!(started_with),
            serde_json::json!(env_options)
        ));
    }
    if state.env != env || state.seed != seed {
        return Err(format!(
            "{}: checkpoint is env {} seed {}, asked for env {env} seed {seed}",
            dir.display(),
            state.env,
            state.seed,
        ));
    }
    check_same_agent(out, cfg)?;
    write_config(out, cfg)?;
    // An earlier stop's reason no longer describes the run once it goes on.
    let _ = fs::remove_file(out.join("failure.txt"));
    Ok((dir, state))
}

/// A new run's files in `out`: `config.toml`, `run.json` (`run`), and no metrics of an
/// earlier attempt (nor the `extra` files); a directory that holds a run is refused.
pub(crate) fn start_fresh(
    out: &Path,
    cfg: &Config,
    run: &serde_json::Value,
    extra: &[&str],
) -> Result<(), String> {
    if checkpoint::latest(out).is_some() {
        return Err(format!(
            "{}: already holds a run; pass --resume to continue it or choose another --out",
            out.display()
        ));
    }
    // A damaged checkpoint is still a run: never started over silently.
    if let Err(e) = checkpoint::find(out) {
        return Err(format!(
            "{e}; {} holds a damaged run: remove its checkpoint to start again, or choose \
             another --out",
            out.display()
        ));
    }
    write_config(out, cfg)?;
    // Where it started: which SIMD class and C library its CPU bytes depend on.
    let mut run = run.clone();
    if let Some(fields) = run.as_object_mut() {
        let platform = serde_json::to_value(crate::platform::Platform::this())
            .map_err(|e| format!("run.json: {e}"))?;
        fields.insert("platform".into(), platform);
    }
    replace(&out.join("run.json"), format!("{run}\n").as_bytes())?;
    for name in ["metrics.csv", "metrics.jsonl", "failure.txt"]
        .iter()
        .chain(extra)
    {
        let _ = fs::remove_file(out.join(name));
    }
    Ok(())
}

/// A resumed run must keep the agent it was started with (rule, networks, update); the
/// `[train]` keys (e.g. a longer `total_steps`) may change.
pub fn check_same_agent(out: &Path, cfg: &Config) -> Result<(), String> {
    let (saved, path) = read_config(out)?;
    match saved.agent.first_difference(&cfg.agent)? {
        None => Ok(()),
        Some((key, v, now)) => Err(format!(
            "{}: the run was started with agent.{key} = {v}, the resume asks for {}",
            path.display(),
            now.map_or("nothing".into(), |x| x.to_string())
        )),
    }
}

pub(crate) fn write_config(out: &Path, cfg: &Config) -> Result<(), String> {
    let text = toml::to_string(cfg).map_err(|e| e.to_string())?;
    replace(&out.join("config.toml"), text.as_bytes())
}

/// Replaces a file of the run directory whole ([`durable::replace`]); the error names it.
pub(crate) fn replace(path: &Path, bytes: &[u8]) -> Result<(), String> {
    durable::replace(Site::Run, path, bytes).map_err(|e| e.to_string())
}

/// Appends `rows` to the table at `path` (after `header`, if the file is new) by
/// replacing it whole, so a kill leaves it with or without the rows, never a torn line.
pub(crate) fn append_rows(path: &Path, header: Option<&str>, rows: &str) -> Result<(), String> {
    let mut text = match fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            header.map_or(String::new(), |h| format!("{h}\n"))
        }
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    text.push_str(rows);
    replace(path, text.as_bytes())
}

/// A run directory's resolved `config.toml`, and its path.
pub(crate) fn read_config(out: &Path) -> Result<(Config, PathBuf), String> {
    let path = out.join("config.toml");
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((Config::parse(&text, &path.display().to_string())?, path))
}

/// Ends a run on an error: the message, with the step and place of the last good
/// checkpoint or that there is none to resume, goes to `failure.txt` (if the disk still
/// takes it) and back to the caller. Checkpoints are only ever replaced whole, so the last
/// one is intact.
pub(crate) fn stop(out: &Path, what: &str) -> String {
    let kept = match checkpoint::latest(out) {
        Some(dir) => match read_state(&dir) {
            Ok(s) => format!(
                "the last good checkpoint, step {}, is kept in {} (--resume continues from it)",
                s.step,
                dir.display()
            ),
            Err(_) => format!("the last checkpoint is kept in {}", dir.display()),
        },
        None => "no checkpoint was written, so nothing can be resumed (start the run again \
                 without --resume)"
            .into(),
    };
    let msg = format!("{what}; {kept}");
    let _ = replace(&out.join("failure.txt"), format!("{msg}\n").as_bytes());
    msg
}

pub(crate) fn save_checkpoint(
    out: &Path,
    state: &LoopState,
    agent: &Agent,
    replay: &Replay,
) -> Result<(), String> {
    save_checkpoint_with(out, state, agent, replay, &[])
}

/// [`save_checkpoint`] with more files of the loop's own (`(name, bytes)`), in the same
/// checkpoint and manifest.
pub(crate) fn save_checkpoint_with(
    out: &Path,
    state: &LoopState,
    agent: &Agent,
    replay: &Replay,
    extra: &[(String, Vec<u8>)],
) -> Result<(), String> {
    // The actor for PyTorch/JAX readers, in the checkpoint so it always matches it.
    let actor = export::actor_safetensors(agent, &state.env, state.step).map_err(|e| {
        let what = format!("stopped at step {}: {}: {e}", state.step, ACTOR_FILE);
        stop(out, &what)
    })?;
    checkpoint::save(out, |files| {
        files.write("tensors.bin", |w| write_tensors(w, &agent.snapshot()))?;
        files.write(ACTOR_FILE, |w| io::Write::write_all(w, &actor))?;
        files.write("replay.bin", |w| replay.write_to(w))?;
        for (name, bytes) in extra {
            files.write(name, |w| io::Write::write_all(w, bytes))?;
        }
        let json = serde_json::to_vec_pretty(state).map_err(io::Error::other)?;
        files.write("state.json", |w| io::Write::write_all(w, &json))
    })
    .map_err(|e| {
        let what = format!(
            "stopped at step {}: writing the checkpoint failed: {e}",
            state.step
        );
        stop(out, &what)
    })
}

/// Before a checkpoint: a non-finite parameter (overflow through finite steps) must not
/// replace the last good one, so the run stops, naming it.
pub(crate) fn check_finite(out: &Path, step: usize, agent: &Agent) -> Result<(), String> {
    match agent.first_non_finite_parameter() {
        Some(path) => Err(stop(
            out,
            &format!(
                "stopped at step {step}: rule {}: non-finite parameter {path}",
                agent.head.rule.name()
            ),
        )),
        None => Ok(()),
    }
}

/// A training loop's progress report: after an evaluation, every 100 steps and at its
/// last step, with the rate since this process started (`first_step` at `started`).
pub(crate) fn tick(
    progress: &mut dyn FnMut(&crate::train::Progress),
    state: &LoopState,
    (first_step, last_step, total): (usize, usize, usize),
    started: std::time::Instant,
    eval: Option<EvalRow>,
    last_return: Option<f64>,
) {
    if eval.is_some() || state.step.is_multiple_of(100) || state.step == last_step {
        let done = state.step - first_step;
        progress(&crate::train::Progress {
            step: state.step,
            total,
            steps_per_second: done as f64 / started.elapsed().as_secs_f64().max(1e-9),
            last_return,
            eval,
        });
    }
}

/// A checkpoint's loop state; every error names the file.
pub(crate) fn read_state(dir: &Path) -> Result<LoopState, String> {
    let path = dir.join("state.json");
    let named = |e: String| format!("{}: {e}", path.display());
    let text = fs::read_to_string(&path).map_err(|e| named(e.to_string()))?;
    let state: LoopState = serde_json::from_str(&text).map_err(|e| named(e.to_string()))?;
    state.rng.restore().map_err(named)?;
    if let Some(i) = state.obs.iter().position(|x| !x.is_finite()) {
        return Err(named(format!("obs[{i}] is {}", state.obs[i])));
    }
    if let Some(s) = &state.env_state
        && let Some(i) = s.iter().position(|x| !x.is_finite())
    {
        return Err(named(format!("env_state[{i}] is {}", s[i])));
    }
    if !state.episode_return.is_finite() || state.last_return.is_some_and(|r| !r.is_finite()) {
        return Err(named("episode_return or last_return is not finite".into()));
    }
    Ok(state)
}

pub(crate) const CSV_HEADER: &str = "step,phase,eval_return,eval_return_std,eval_success,train_return,critic_loss,actor_loss,temperature,entropy,value,critic_grad_norm,floor_fraction,clipped_rewards,wall_seconds";

pub(crate) fn append_metrics(out: &Path, row: &EvalRow) -> Result<(), String> {
    let r = row;
    let text = format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}\n",
        r.step,
        r.phase,
        r.eval_return,
        r.eval_return_std,
        r.eval_success,
        r.train_return,
        r.critic_loss,
        r.actor_loss,
        r.temperature,
        r.entropy,
        r.value,
        r.critic_grad_norm,
        r.floor_fraction,
        r.clipped_rewards,
        r.wall_seconds
    );
    append_rows(&out.join("metrics.csv"), Some(CSV_HEADER), &text)?;
    // serde_json writes NaN as null, which readers take as missing.
    let line = serde_json::to_string(row).map_err(|e| e.to_string())?;
    append_rows(&out.join("metrics.jsonl"), None, &format!("{line}\n"))
}

/// Drops metric rows after `step` (written after the checkpoint a resume starts from),
/// in the metrics and in the `extra` CSV files whose first column is the step. Each file
/// is replaced whole: a kill here leaves it as it was, and the next resume drops the same
/// rows.
pub(crate) fn truncate_metrics(out: &Path, step: usize, extra: &[&str]) -> Result<(), String> {
    for name in ["metrics.csv", "metrics.jsonl"].iter().chain(extra) {
        let path = out.join(name);
        let text = match fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
            Err(e) => return Err(format!("{}: {e}", path.display())),
        };
        // A line that is neither the CSV header nor a row with a step is damage, not
        // something to keep or drop silently.
        let mut keep: Vec<&str> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if i == 0 && name.ends_with(".csv") {
                if !line.starts_with("step,") {
                    return Err(format!(
                        "{}: line 1: expected the header (step,…), found `{line}`",
                        path.display()
                    ));
                }
                keep.push(line);
                continue;
            }
            match row_step(line, name) {
                Some(s) if s <= step => keep.push(line),
                Some(_) => {}
                None => {
                    return Err(format!(
                        "{}: line {}: not a metrics row (no step)",
                        path.display(),
                        i + 1
                    ));
                }
            }
        }
        let mut body = keep.join("\n");
        if !body.is_empty() {
            body.push('\n');
        }
        if body != text {
            replace(&path, body.as_bytes())?;
        }
    }
    Ok(())
}

fn row_step(line: &str, file: &str) -> Option<usize> {
    if file.ends_with(".csv") {
        line.split(',').next()?.parse().ok()
    } else {
        serde_json::from_str::<serde_json::Value>(line).ok()?["step"]
            .as_u64()
            .map(|s| s as usize)
    }
}
