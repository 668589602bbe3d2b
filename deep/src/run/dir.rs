//! A run directory and its lifecycle: `RunDir::open` takes the lock, then a run starts
//! fresh (`RunDir::start`: `config.toml`, `run.json`, no tables of an earlier attempt)
//! or resumes (`RunDir::resume` reads and checks the checkpoint's contents before any
//! file is rewritten, `RunDir::resumed` then records the resume); `RunDir::checkpoint`
//! writes everything the run has; `RunDir::stop` ends it on an error with `failure.txt`.
//! Every file is replaced whole ([`durable::replace`]), so a kill leaves each one as it
//! was before or after a write, never torn; [`RunLock`] keeps a second process out. The
//! file names are [`files`].

use super::state::{Episode, LoopState};
use crate::agent::Agent;
use crate::checkpoint::{self, read_tensors, write_tensors};
use crate::config::Config;
use crate::durable::{self, Site};
use crate::env::EnvOptions;
use crate::export;
use crate::lock::RunLock;
use crate::params::NamedTensor;
use crate::replay::Replay;
use crate::task_set::TaskSet;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// Every file a run directory holds, by name.
pub mod files {
    /// The resolved config (the run's identity: its `[agent]` keys never change).
    pub const CONFIG: &str = "config.toml";
    /// The environment (or task set) and seed, for `successrl report`.
    pub const RUN_JSON: &str = "run.json";
    pub const METRICS_CSV: &str = "metrics.csv";
    pub const METRICS_JSONL: &str = "metrics.jsonl";
    /// Why the run stopped on an error, and where it can resume.
    pub const FAILURE: &str = "failure.txt";
    /// A multitask set's per-task evaluations, one row per task and evaluation.
    pub const TASK_METRICS: &str = "tasks.csv";
    /// The critic's gradient on each task's rows, per evaluation.
    pub const GRADIENT_METRICS: &str = "task_gradients.csv";
    /// The calibration over training: one row per evaluation and task (`all`: pooled).
    pub const CALIBRATION: &str = "calibration.csv";
    /// What a failed simulator child wrote to its stderr (its traceback), appended.
    pub const SIMULATOR_LOG: &str = crate::env::bridge::LOG;
    /// The tables whose rows a resume drops after its checkpoint's step.
    pub const TABLES: [&str; 3] = [TASK_METRICS, GRADIENT_METRICS, CALIBRATION];

    /// In the checkpoint: every learned tensor ([`crate::agent::Agent::snapshot`]).
    pub const TENSORS: &str = crate::checkpoint::TENSORS;
    /// In the checkpoint: the loop's state (step, generator, a set of one's episode).
    pub const STATE: &str = crate::checkpoint::STATE;
    /// In the checkpoint: a multitask set's episodes in progress, one per task.
    pub const EPISODES: &str = "tasks.json";
    /// In the checkpoint: the actor for PyTorch/JAX readers ([`crate::export`]).
    pub const ACTOR: &str = crate::export::ACTOR_FILE;

    /// In the checkpoint: task `k`'s replay buffer ([`crate::replay::Replay::write_to`]).
    pub fn replay(k: usize) -> String {
        match k {
            0 => "replay.bin".into(),
            k => format!("replay.{k}.bin"),
        }
    }
}

/// An open run directory: the lock is held until it is dropped.
pub(crate) struct RunDir {
    out: PathBuf,
    _lock: RunLock,
}

/// What a checkpoint holds, read back for a resume.
pub(crate) struct Restored {
    /// The checkpoint directory (errors name its files).
    pub(crate) dir: PathBuf,
    pub(crate) state: LoopState,
    pub(crate) tensors: Vec<NamedTensor>,
    /// One per task, where the run collects.
    pub(crate) replays: Vec<Replay>,
    /// A multitask set's episodes (`tasks.json`), where the run collects.
    pub(crate) episodes: Option<Vec<Episode>>,
}

impl Restored {
    /// `file` of the checkpoint, with `e`: the error line of a damaged content.
    pub(crate) fn named(&self, file: &str, e: impl std::fmt::Display) -> String {
        format!("{}: {e}", self.dir.join(file).display())
    }
}

impl RunDir {
    /// Creates `out` if needed and takes its lock.
    pub(crate) fn open(out: &Path) -> Result<Self, String> {
        fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
        Ok(Self {
            _lock: RunLock::acquire(out)?,
            out: out.to_path_buf(),
        })
    }

    /// A new run's files: `config.toml`, `run.json` (`run`, with the platform), and no
    /// tables of an earlier attempt; a directory that holds a run is refused.
    pub(crate) fn start(&self, cfg: &Config, run: &serde_json::Value) -> Result<(), String> {
        let out = &self.out;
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
                .map_err(|e| format!("{}: {e}", files::RUN_JSON))?;
            fields.insert("platform".into(), platform);
        }
        replace(&out.join(files::RUN_JSON), format!("{run}\n").as_bytes())?;
        for name in [files::METRICS_CSV, files::METRICS_JSONL, files::FAILURE]
            .iter()
            .chain(&files::TABLES)
        {
            let _ = fs::remove_file(out.join(name));
        }
        Ok(())
    }

    /// The latest checkpoint, which must be of `env` (with the `env_options` its run.json
    /// names) and `seed` with the agent of `cfg`, and its contents: the tensors, and where
    /// the run collects (`replays` buffers) its buffers and, for a multitask set
    /// (`episodes`), its episodes. Nothing is written: once the contents are restored,
    /// [`RunDir::resumed`] records the resume (its `[train]` keys may change, e.g. a
    /// longer total_steps), so a refused resume leaves the run as it was.
    pub(crate) fn resume(
        &self,
        env: &str,
        env_options: &EnvOptions,
        seed: u64,
        cfg: &Config,
        replays: usize,
        episodes: bool,
    ) -> Result<Restored, String> {
        let out = &self.out;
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
                dir.join(files::STATE).display(),
                state.step,
                cfg.train.total_steps
            ));
        }
        // run.json names the run for `report`; a damaged or different one is not resumed
        // into.
        let run_json = out.join(files::RUN_JSON);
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
        let started_with = EnvOptions::from_run_json(&named)
            .map_err(|e| format!("{}: {e}", run_json.display()))?;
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
        let tensors = read_tensors(&dir.join(files::TENSORS))?;
        let replays = (0..replays)
            .map(|k| Replay::load(&dir.join(files::replay(k))))
            .collect::<Result<Vec<_>, _>>()?;
        let episodes = match episodes {
            true => {
                let path = dir.join(files::EPISODES);
                let named = |e: String| format!("{}: {e}", path.display());
                let text = fs::read_to_string(&path).map_err(|e| named(e.to_string()))?;
                Some(serde_json::from_str(&text).map_err(|e| named(e.to_string()))?)
            }
            false => None,
        };
        Ok(Restored {
            dir,
            state,
            tensors,
            replays,
            episodes,
        })
    }

    /// After a resume's contents are restored: the run's `config.toml` records `cfg`, an
    /// earlier stop's `failure.txt` goes (it no longer describes the run), and the tables
    /// lose the rows written after the checkpoint at `step`.
    pub(crate) fn resumed(&self, cfg: &Config, step: usize) -> Result<(), String> {
        write_config(&self.out, cfg)?;
        let _ = fs::remove_file(self.out.join(files::FAILURE));
        truncate_tables(&self.out, step)
    }

    /// Ends a run on an error: the message, with the step and place of the last good
    /// checkpoint or that there is none to resume, goes to `failure.txt` (if the disk
    /// still takes it) and back to the caller. Checkpoints are only ever replaced whole, so
    /// the last one is intact.
    pub(crate) fn stop(&self, what: &str) -> String {
        stop(&self.out, what)
    }

    /// The checkpoint of everything the run has: the agent's tensors and its actor as
    /// safetensors, each task's replay buffer where it collects (`replay.bin`,
    /// `replay.1.bin`, …), a multitask set's episodes (`episodes`, in `tasks.json`) and
    /// the loop state. A non-finite parameter (overflow through finite steps) never
    /// replaces the last good checkpoint: the run stops, naming it.
    pub(crate) fn checkpoint(
        &self,
        state: &LoopState,
        agent: &Agent,
        replays: &[Replay],
        episodes: Option<&[Episode]>,
    ) -> Result<(), String> {
        if let Some(path) = agent.first_non_finite_parameter() {
            return Err(self.stop(&format!(
                "stopped at step {}: rule {}: non-finite parameter {path}",
                state.step,
                agent.head.rule.name()
            )));
        }
        // The actor for PyTorch/JAX readers, in the checkpoint so it always matches it.
        let actor = export::actor_safetensors(agent, &state.env, state.step).map_err(|e| {
            self.stop(&format!(
                "stopped at step {}: {}: {e}",
                state.step,
                files::ACTOR
            ))
        })?;
        let episodes = match episodes {
            Some(e) => Some(
                serde_json::to_vec_pretty(e)
                    .map_err(|e| self.stop(&format!("{}: {e}", files::EPISODES)))?,
            ),
            None => None,
        };
        checkpoint::save(&self.out, |f| {
            f.write(files::TENSORS, |w| write_tensors(w, &agent.snapshot()))?;
            f.write(files::ACTOR, |w| io::Write::write_all(w, &actor))?;
            if let Some(first) = replays.first() {
                f.write(&files::replay(0), |w| first.write_to(w))?;
            }
            if let Some(json) = &episodes {
                f.write(files::EPISODES, |w| io::Write::write_all(w, json))?;
            }
            for (k, replay) in replays.iter().enumerate().skip(1) {
                f.write(&files::replay(k), |w| replay.write_to(w))?;
            }
            let json = serde_json::to_vec_pretty(state).map_err(io::Error::other)?;
            f.write(files::STATE, |w| io::Write::write_all(w, &json))
        })
        .map_err(|e| {
            self.stop(&format!(
                "stopped at step {}: writing the checkpoint failed: {e}",
                state.step
            ))
        })
    }
}

/// A resumed run must keep the agent it was started with (rule, networks, update); the
/// `[train]` keys (e.g. a longer `total_steps`) may change.
pub fn check_same_agent(out: &Path, cfg: &Config) -> Result<(), String> {
    let (mut saved, path) = read_config(out)?;
    // A multitask run records its `agent.task_bounds`; one started before the key existed
    // (or a config that leaves it to the run) has the protocol's choice.
    let (protocol, rule) = (saved.train.protocol, saved.agent.rule);
    let saved_bounds = &mut saved.agent.task_bounds;
    match (*saved_bounds, cfg.agent.task_bounds) {
        (None, Some(_)) => *saved_bounds = Some(TaskSet::stored_bounds(None, protocol, rule)),
        (Some(b), None) if b == TaskSet::stored_bounds(None, cfg.train.protocol, rule) => {
            *saved_bounds = None
        }
        _ => {}
    }
    match saved.agent.first_difference(&cfg.agent)? {
        None => Ok(()),
        Some((key, v, now)) => Err(format!(
            "{}: the run was started with agent.{key} = {v}, the resume asks for {}",
            path.display(),
            now.map_or("nothing".into(), |x| x.to_string())
        )),
    }
}

fn write_config(out: &Path, cfg: &Config) -> Result<(), String> {
    let text = toml::to_string(cfg).map_err(|e| e.to_string())?;
    replace(&out.join(files::CONFIG), text.as_bytes())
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
    let path = out.join(files::CONFIG);
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((Config::parse(&text, &path.display().to_string())?, path))
}

/// [`RunDir::stop`] for a directory this process may not hold (a failed start).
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
    let _ = replace(&out.join(files::FAILURE), format!("{msg}\n").as_bytes());
    msg
}

/// A checkpoint's loop state; every error names the file.
pub(crate) fn read_state(dir: &Path) -> Result<LoopState, String> {
    let path = dir.join(files::STATE);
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

/// Drops metric rows after `step` (written after the checkpoint a resume starts from),
/// in the metrics and in the [`files::TABLES`], whose first column is the step. Each file
/// is replaced whole: a kill here leaves it as it was, and the next resume drops the same
/// rows.
fn truncate_tables(out: &Path, step: usize) -> Result<(), String> {
    for name in [files::METRICS_CSV, files::METRICS_JSONL]
        .iter()
        .chain(&files::TABLES)
    {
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
