//! Converts Minari, ExORL and TD-MPC2 data to the canonical format. The source formats
//! are read by their own tools' libraries in the Python child
//! `python -m successrl_sim.datasets` (h5py for Minari, numpy for ExORL, a restricted
//! unpickler for TD-MPC2's torch files, dm_control for ExORL's reward relabelling), which
//! streams episodes to this side in the frames of its docstring; the checks and the
//! format live here, once.

use super::Meta;
use super::writer::{Episode, Writer};
use crate::env::bridge::{BridgeOptions, keep_tail};
use crate::env::suites::{self, Task};
use serde::Deserialize;
use std::collections::VecDeque;
use std::io::{BufReader, Read};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread;
use successrl_tabular::reward_range::RewardRange;

/// A source format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Minari,
    Exorl,
    Tdmpc2,
}

impl Format {
    pub fn parse(name: &str) -> Result<Self, String> {
        match name {
            "minari" => Ok(Self::Minari),
            "exorl" => Ok(Self::Exorl),
            "tdmpc2" => Ok(Self::Tdmpc2),
            _ => Err(format!(
                "unknown dataset format `{name}` (known: minari, exorl, tdmpc2)"
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Minari => "minari",
            Self::Exorl => "exorl",
            Self::Tdmpc2 => "tdmpc2",
        }
    }
}

/// What to import.
pub struct Request {
    pub format: Format,
    pub source: PathBuf,
    pub out: PathBuf,
    /// The registry task the data belongs to: its observation and action widths and its
    /// reward range are checked, and ExORL rewards are relabelled with its reward function.
    /// Multitask (TD-MPC2) data is checked against each episode's MT80 task by index.
    pub task: Option<Task>,
    /// Clip rewards outside the task's range into it and count them (meta.json's
    /// `clipped_rewards`) instead of stopping.
    pub clip_rewards: bool,
}

/// Import progress: episodes done of the total the source announced.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    pub episodes: usize,
    pub total: usize,
    pub transitions: u64,
}

#[derive(Deserialize)]
struct MetaFrame {
    obs_dim: usize,
    action_dim: usize,
    episodes: usize,
    tasks: usize,
    dataset_id: Option<String>,
    ref_min_score: Option<f64>,
    ref_max_score: Option<f64>,
}

#[derive(Deserialize)]
struct EpisodeFrame {
    file: String,
    episode: String,
    task: u32,
    steps: usize,
}

#[derive(Deserialize)]
struct DoneFrame {
    episodes: usize,
    steps: u64,
}

/// Runs the import; on any error nothing is left at `out` (the partial directory is
/// removed) and the message names the source file, episode and key where known.
pub fn run(req: &Request, progress: &mut dyn FnMut(Progress)) -> Result<Meta, String> {
    let source = locate(req)?;
    let req = &Request {
        source,
        format: req.format,
        out: req.out.clone(),
        task: req.task.clone(),
        clip_rewards: req.clip_rewards,
    };
    let options = BridgeOptions::from_env()?;
    let mut cmd = Command::new(&options.python);
    cmd.args([
        "-m",
        "successrl_sim.datasets",
        "--format",
        req.format.name(),
    ])
    .arg("--source")
    .arg(&req.source)
    .env("PYTHONPATH", &options.package_dir)
    .env("MUJOCO_GL", "disable")
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    let relabel = match (req.format, &req.task) {
        (Format::Exorl, Some(task)) if task.source == "dmc" => Some(task),
        (Format::Exorl, Some(task)) => {
            return Err(format!(
                "{}: ExORL data is relabelled with a dm_control task's reward; {} is a {} task",
                req.source.display(),
                task.env_name(),
                task.source
            ));
        }
        (Format::Exorl, None) => {
            return Err(format!(
                "{}: ExORL rewards are relabelled for a task: pass --task (e.g. exorl/walker-run)",
                req.source.display()
            ));
        }
        _ => None,
    };
    if let Some(task) = relabel {
        cmd.args(["--relabel-source", &task.source, "--relabel-name", &task.id]);
    }
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", options.python.display()))?;
    let stderr_pipe = child.stderr.take().expect("piped stderr");
    let stderr = Arc::new(Mutex::new(VecDeque::new()));
    let tail = Arc::clone(&stderr);
    let reader = thread::spawn(move || keep_tail(stderr_pipe, &tail));
    let mut stdout = BufReader::with_capacity(1 << 20, child.stdout.take().expect("piped"));

    let result = convert(req, &mut stdout, progress);
    if let Err(Failure::Data(_)) = result {
        // Our own check failed while the reader may still be writing: stop it.
        let _ = child.kill();
    }
    drop(stdout);
    let status = child.wait().map_err(|e| e.to_string())?;
    let _ = reader.join();
    let tail: Vec<u8> = stderr.lock().expect("stderr").iter().copied().collect();
    let tail = String::from_utf8_lossy(&tail).trim().to_string();
    match result {
        Err(Failure::Data(e)) => Err(e),
        // The output ended early: the reader's own message (file, episode, key) says why.
        Err(Failure::Stream(e)) if tail.is_empty() => Err(format!("{e}; {status}")),
        Err(Failure::Stream(_)) => Err(tail),
        Ok(_) if !status.success() => Err(format!(
            "{}: the {} reader ended with {status}: {tail}",
            req.source.display(),
            req.format.name()
        )),
        Ok(meta) => Ok(meta),
    }
}

/// The source path; for Minari also a dataset id (`D4RL/pen/expert-v2`) looked up where
/// Minari keeps datasets: `$MINARI_DATASETS_PATH`, else `~/.minari/datasets`.
fn locate(req: &Request) -> Result<PathBuf, String> {
    if req.source.exists() {
        return Ok(req.source.clone());
    }
    let mut tried = vec![req.source.display().to_string()];
    if req.format == Format::Minari && req.source.is_relative() {
        let roots = [
            std::env::var_os("MINARI_DATASETS_PATH").map(PathBuf::from),
            std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".minari/datasets")),
        ];
        for root in roots.into_iter().flatten() {
            let path = root.join(&req.source);
            if path.exists() {
                return Ok(path);
            }
            tried.push(path.display().to_string());
        }
    }
    Err(format!(
        "{}: no such file or directory",
        tried.join(", nor ")
    ))
}

/// Why a conversion stopped: the reader's stream broke off (its stderr says why), or the
/// data failed a check here.
enum Failure {
    Stream(String),
    Data(String),
}

/// Reads the frames and writes the dataset.
fn convert(
    req: &Request,
    r: &mut impl Read,
    progress: &mut dyn FnMut(Progress),
) -> Result<Meta, Failure> {
    let src = req.source.display().to_string();
    let data = Failure::Data;
    let (tag, meta) = frame(r, &src)?;
    if &tag != b"META" {
        return Err(data(format!("{src}: the reader sent {tag:?} before META")));
    }
    let meta: MetaFrame = header(&meta, &src, "META").map_err(data)?;
    let padded = check_widths(req, &meta).map_err(data)?;
    let bounds = reward_bounds(req, padded.as_deref()).map_err(data)?;
    let mut writer =
        Writer::create(&req.out, meta.obs_dim, meta.action_dim, meta.tasks).map_err(data)?;
    if let Some(bounds) = bounds {
        writer
            .bound_rewards(bounds, req.clip_rewards)
            .map_err(data)?;
    }
    let mut done = 0;
    loop {
        let (tag, head) = frame(r, &src)?;
        match &tag {
            b"EPIS" => {
                let ep: EpisodeFrame = header(&head, &src, "EPIS").map_err(data)?;
                let at = |e: String| data(format!("{}: {}: {e}", ep.file, ep.episode));
                let cut = |e: String| Failure::Stream(format!("{}: {}: {e}", ep.file, ep.episode));
                let (d, a, t) = (meta.obs_dim, meta.action_dim, ep.steps);
                let observations: Vec<f32> = payload(r, (t + 1) * d).map_err(cut)?;
                let actions: Vec<f32> = payload(r, t * a).map_err(cut)?;
                let rewards: Vec<f64> = payload(r, t).map_err(cut)?;
                let terminated: Vec<u8> = payload(r, t).map_err(cut)?;
                let truncated: Vec<u8> = payload(r, t).map_err(cut)?;
                if let Some(tasks) = &padded {
                    check_padding(tasks, ep.task, &observations, &actions, d, a).map_err(at)?;
                }
                writer
                    .episode(&Episode {
                        observations: &observations,
                        actions: &actions,
                        rewards: &rewards,
                        terminated: &terminated.iter().map(|&f| f != 0).collect::<Vec<_>>(),
                        truncated: &truncated.iter().map(|&f| f != 0).collect::<Vec<_>>(),
                        task: ep.task,
                    })
                    .map_err(at)?;
                done += 1;
                progress(Progress {
                    episodes: done,
                    total: meta.episodes,
                    transitions: writer.transitions(),
                });
            }
            b"DONE" => {
                let end: DoneFrame = header(&head, &src, "DONE").map_err(data)?;
                if (end.episodes, end.steps) != (done, writer.transitions()) {
                    return Err(data(format!(
                        "{src}: the reader announced {} episodes / {} steps, {done} / {} arrived",
                        end.episodes,
                        end.steps,
                        writer.transitions()
                    )));
                }
                let source = super::Provenance {
                    format: req.format.name().into(),
                    path: src.clone(),
                    dataset_id: meta.dataset_id,
                    ref_min_score: meta.ref_min_score,
                    ref_max_score: meta.ref_max_score,
                    relabelled_for: (req.format == Format::Exorl)
                        .then(|| req.task.as_ref().map(Task::env_name))
                        .flatten(),
                };
                return writer
                    .finish(req.task.as_ref().map(Task::env_name), source)
                    .map_err(data);
            }
            other => {
                return Err(data(format!(
                    "{src}: the reader sent an unknown frame {other:?}"
                )));
            }
        }
    }
}

/// The reward range of each task slot where the import knows the task (Definition 4.3's
/// `[−R₋, R₊]`): `req.task`'s, or for multitask data each MT80 task's by index. Without a
/// task only finiteness can be checked here (a run checks its task's range at load).
fn reward_bounds(
    req: &Request,
    padded: Option<&[Task]>,
) -> Result<Option<Vec<(String, RewardRange)>>, String> {
    let bounds = match (padded, &req.task) {
        (Some(tasks), _) => tasks.iter().map(|t| (t.env_name(), t.reward)).collect(),
        (None, Some(task)) => vec![(task.env_name(), task.reward)],
        (None, None) if req.clip_rewards => {
            return Err(format!(
                "{}: --clip-rewards needs the task's reward range: pass --suite and --task",
                req.source.display()
            ));
        }
        (None, None) => return Ok(None),
    };
    Ok(Some(bounds))
}

/// The widths the data must have for `req.task`; for multitask (TD-MPC2) data the
/// registry tasks by index, whose native widths bound the non-zero columns.
fn check_widths(req: &Request, meta: &MetaFrame) -> Result<Option<Vec<Task>>, String> {
    let src = req.source.display();
    if meta.tasks > 1 {
        let tasks = mt80_by_index()?;
        if meta.tasks != tasks.len() {
            return Err(format!(
                "{src}: {} task slots, MT80 has {}",
                meta.tasks,
                tasks.len()
            ));
        }
        let (obs, act) = tasks[0].pad.unwrap_or((0, 0));
        if (meta.obs_dim, meta.action_dim) != (obs, act) {
            return Err(format!(
                "{src}: observations/actions padded to {}/{}, MT80 pads to {obs}/{act} \
                 (deep/src/env/tasks.toml)",
                meta.obs_dim, meta.action_dim
            ));
        }
        return Ok(Some(tasks));
    }
    if let Some(task) = &req.task
        && (meta.obs_dim, meta.action_dim) != (task.obs_dim, task.action_dim)
    {
        return Err(format!(
            "{src}: {}-d observations and {}-d actions, task {} has {} and {}",
            meta.obs_dim,
            meta.action_dim,
            task.env_name(),
            task.obs_dim,
            task.action_dim
        ));
    }
    Ok(None)
}

/// MT80's registry tasks in the order of TD-MPC2's task index (multitask data).
pub fn mt80_by_index() -> Result<Vec<Task>, String> {
    let mut tasks = suites::suite("mt80")?;
    tasks.sort_by_key(|t| t.index);
    Ok(tasks)
}

/// Padded columns beyond a task's native widths must be zero: anything else means the
/// task index does not match the data.
fn check_padding(
    tasks: &[Task],
    task: u32,
    obs: &[f32],
    actions: &[f32],
    d: usize,
    a: usize,
) -> Result<(), String> {
    let t = tasks
        .get(task as usize)
        .ok_or_else(|| format!("task index {task} is outside MT80's {}", tasks.len()))?;
    for (key, values, width, native) in [
        ("obs", obs, d, t.obs_dim),
        ("action", actions, a, t.action_dim),
    ] {
        if let Some(i) = values
            .chunks(width)
            .position(|row| row[native..].iter().any(|&x| x != 0.0))
        {
            return Err(format!(
                "key '{key}' row {i} has non-zero values beyond the {native} columns of task \
                 {task} ({}); is the task index right?",
                t.name
            ));
        }
    }
    Ok(())
}

fn frame(r: &mut impl Read, src: &str) -> Result<([u8; 4], Vec<u8>), Failure> {
    let cut = |e: std::io::Error| {
        Failure::Stream(format!("{src}: the reader's output ended early ({e})"))
    };
    let mut tag = [0u8; 4];
    r.read_exact(&mut tag).map_err(cut)?;
    let mut len = [0u8; 4];
    r.read_exact(&mut len).map_err(cut)?;
    let mut head = vec![0u8; u32::from_le_bytes(len) as usize];
    r.read_exact(&mut head).map_err(cut)?;
    Ok((tag, head))
}

fn header<T: for<'de> Deserialize<'de>>(bytes: &[u8], src: &str, tag: &str) -> Result<T, String> {
    serde_json::from_slice(bytes).map_err(|e| format!("{src}: malformed {tag} header: {e}"))
}

fn payload<T: bytemuck::Pod + Default + Clone>(
    r: &mut impl Read,
    n: usize,
) -> Result<Vec<T>, String> {
    let mut v = vec![T::default(); n];
    r.read_exact(bytemuck::cast_slice_mut(&mut v))
        .map_err(|e| format!("the reader's output ended mid-episode ({e})"))?;
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::dataset::writer::partial;
    use serde_json::json;
    use std::path::Path;

    fn frame(tag: &[u8; 4], head: serde_json::Value, payload: &[Vec<u8>]) -> Vec<u8> {
        let head = head.to_string().into_bytes();
        let mut out = tag.to_vec();
        out.extend((head.len() as u32).to_le_bytes());
        out.extend(head);
        payload.iter().for_each(|p| out.extend(p));
        out
    }

    /// What the reader sends for single-task episodes in Pendulum's widths (3, 1).
    fn stream(rewards: &[Vec<f64>]) -> Vec<u8> {
        let meta = json!({ "obs_dim": 3, "action_dim": 1, "episodes": rewards.len(), "tasks": 1 });
        let mut out = frame(b"META", meta, &[]);
        for (e, r) in rewards.iter().enumerate() {
            let t = r.len();
            let mut truncated = vec![0u8; t];
            truncated[t - 1] = 1;
            let head = json!({ "file": "src.hdf5", "episode": format!("episode_{e}"),
                "task": 0, "steps": t });
            let payload = [
                bytemuck::cast_slice(&vec![0.5f32; (t + 1) * 3]).to_vec(),
                bytemuck::cast_slice(&vec![0.0f32; t]).to_vec(),
                bytemuck::cast_slice(r).to_vec(),
                vec![0u8; t],
                truncated,
            ];
            out.extend(frame(b"EPIS", head, &payload));
        }
        let steps: usize = rewards.iter().map(Vec::len).sum();
        out.extend(frame(
            b"DONE",
            json!({ "episodes": rewards.len(), "steps": steps }),
            &[],
        ));
        out
    }

    fn import(out: &Path, task: bool, clip: bool, bytes: &[u8]) -> Result<Meta, String> {
        let req = Request {
            format: Format::Minari,
            source: "src".into(),
            out: out.to_path_buf(),
            task: task.then(|| suites::find("debug", "pendulum").unwrap()),
            clip_rewards: clip,
        };
        convert(&req, &mut &bytes[..], &mut |_| {}).map_err(|f| match f {
            Failure::Data(e) | Failure::Stream(e) => e,
        })
    }

    /// debug/pendulum's range is `[−16.27…, 0]`: episode 1 step 2 is the first reward
    /// above it, and episode 2 step 0 the second.
    #[test]
    fn imports_check_rewards_against_the_task_range() {
        let tmp = tempfile::tempdir().unwrap();
        let bytes = stream(&[vec![-1.0; 3], vec![-1.0, 0.0, 1.5, -2.0], vec![0.25]]);
        let strict = tmp.path().join("strict");
        let err = import(&strict, true, false, &bytes).unwrap_err();
        assert!(
            err.starts_with(
                "src.hdf5: episode_1: key 'rewards': step 2 is 1.5, outside the range \
                 [-16.2736044, 0] of debug/pendulum"
            ) && err.contains("--clip-rewards"),
            "{err}"
        );
        assert!(!strict.exists() && !partial(&strict).exists());

        let clipped = tmp.path().join("clipped");
        let meta = import(&clipped, true, true, &bytes).unwrap();
        assert_eq!((meta.clipped_rewards, meta.transitions), (2, 8));
        let data = Dataset::open(&clipped).unwrap();
        assert_eq!(data.meta.clipped_rewards, 2);
        assert_eq!(
            (data.transition(5).reward, data.transition(7).reward),
            (0.0, 0.0)
        );
        assert_eq!(data.transition(6).reward, -2.0);

        // Without a task only finiteness is checked: the values are kept as they are.
        let free = tmp.path().join("free");
        let meta = import(&free, false, false, &bytes).unwrap();
        assert_eq!((meta.clipped_rewards, meta.task), (0, None));
        assert_eq!(Dataset::open(&free).unwrap().transition(5).reward, 1.5);
        let err = import(&tmp.path().join("x"), false, true, &bytes).unwrap_err();
        assert!(
            err.contains("--clip-rewards needs the task's reward range"),
            "{err}"
        );
    }
}
