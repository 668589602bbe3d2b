//! `successrl data import | inspect | collect`: offline datasets for the protocols of
//! Appendix A (see `successrl_deep::dataset`).

use crate::error::{CliError, CliResult};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_deep::dataset::collect::{self, Layout, Policy};
use successrl_deep::dataset::import::{self, Format};
use successrl_deep::dataset::{Dataset, Meta, RewardCheck};
use successrl_deep::env::suites::{self, Task};

#[derive(Subcommand)]
pub enum DataCommand {
    /// Convert a Minari dataset, ExORL episodes or TD-MPC2 chunks to the canonical format.
    Import(ImportArgs),
    /// Counts, widths, reward statistics and episode lengths of a dataset.
    Inspect(InspectArgs),
    /// Collect episodes on a simulator into a Minari dataset (D4RL tasks) or ExORL files
    /// (dm_control tasks) with a random or trained policy.
    Collect(CollectArgs),
    /// A synthetic multitask dataset in the layout of TD-MPC2's MT80 data as imported
    /// (80 task slots, widths padded to 39 and 6, 100-transition episodes), uniform within
    /// each task's widths and reward range: for trying the multitask protocol and the
    /// sampling benchmark without the real data.
    Synth(SynthArgs),
}

#[derive(Args)]
pub struct SynthArgs {
    /// The suite whose tasks and padding the data takes (mt80).
    #[arg(long, default_value = "mt80")]
    suite: String,
    /// Task set: all, mt30, or NAME,NAME,… (as `train --tasks`).
    #[arg(long, default_value = "all")]
    tasks: String,
    /// Transitions in all (rounded up to whole episodes).
    #[arg(long)]
    transitions: usize,
    /// Transitions per episode (TD-MPC2's rows hold 100).
    #[arg(long, default_value_t = 100)]
    episode: usize,
    /// Seeds the synthetic transitions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The dataset directory to write (must not exist).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
pub struct ImportArgs {
    /// A Minari dataset directory or id (looked up under `$MINARI_DATASETS_PATH`, else
    /// `~/.minari/datasets`), a directory of ExORL `.npz` episodes, or a TD-MPC2
    /// `chunk_*.pt` file or directory.
    source: PathBuf,
    /// What SOURCE is: a Minari dataset, ExORL episodes or TD-MPC2 chunks.
    #[arg(long, value_parser = ["minari", "exorl", "tdmpc2"])]
    format: String,
    /// The dataset directory to write (must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Suite of --task.
    #[arg(long, requires = "task")]
    suite: Option<String>,
    /// The task the data belongs to: its widths are checked; ExORL rewards are
    /// relabelled with its reward function (required for ExORL).
    #[arg(long, requires = "suite")]
    task: Option<String>,
    /// Clip rewards outside the task's reward range into it and count them (meta.json's
    /// `clipped_rewards`) instead of stopping at the first one.
    #[arg(long)]
    clip_rewards: bool,
}

#[derive(Args)]
pub struct InspectArgs {
    /// A dataset directory (from `data import`, `collect` or `synth`).
    dir: PathBuf,
}

#[derive(Args)]
pub struct CollectArgs {
    /// Suite of --task (`successrl tasks` lists them).
    #[arg(long)]
    suite: String,
    #[arg(long)]
    task: String,
    /// `random`, or a `successrl train` run directory whose actor acts.
    #[arg(long, default_value = "random")]
    policy: String,
    /// Episodes to record.
    #[arg(long)]
    episodes: usize,
    /// minari (gymnasium tasks) or exorl (dm_control tasks); default by the task's source.
    #[arg(long, value_parser = ["minari", "exorl"])]
    format: Option<String>,
    /// Minari dataset id (default `successrl/<task>/<policy>-v0`) or ExORL algorithm name
    /// (default random / policy).
    #[arg(long)]
    name: Option<String>,
    /// Output root: Minari's datasets directory (MINARI_DATASETS_PATH) or ExORL's
    /// `datasets/`.
    #[arg(long)]
    out: PathBuf,
    /// Seeds the episodes (resets) and the random policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(cmd: &DataCommand) -> CliResult {
    match cmd {
        DataCommand::Import(a) => run_import(a),
        DataCommand::Inspect(a) => run_inspect(a),
        DataCommand::Collect(a) => run_collect(a),
        DataCommand::Synth(a) => run_synth(a),
    }
}

/// Refuses to write `bytes` (`None`: overflowed) for `what` under `out` when the file
/// system holding it has less free space.
fn check_disk(out: &Path, what: &str, bytes: Option<u128>) -> Result<(), CliError> {
    let free = free_disk_bytes(out);
    match (bytes, free) {
        (None, _) => Err(CliError::new(format!(
            "{what}: the dataset's size overflows"
        ))),
        (Some(b), Some(f)) if b > u128::from(f) => Err(CliError::new(format!(
            "{what}: the dataset needs {} of disk, more than the {} free under {}",
            successrl_tabular::memory::human(b),
            successrl_tabular::memory::human(u128::from(f)),
            out.display()
        ))),
        _ => Ok(()),
    }
}

/// Free bytes on the file system of `path` (or of its nearest existing parent).
fn free_disk_bytes(path: &Path) -> Option<u64> {
    let mut dir = path.to_path_buf();
    while !dir.exists() {
        dir = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
    }
    let c = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `st` a writable statvfs.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    (st.f_bavail as u64).checked_mul(st.f_frsize as u64)
}

fn run_synth(a: &SynthArgs) -> CliResult {
    let set = successrl_deep::task_set::TaskSet::parse(&a.suite, &a.tasks).map_err(CliError)?;
    let all = suites::suite(&a.suite).map_err(CliError)?;
    let pad = all[0].pad.ok_or_else(|| {
        CliError::new(format!(
            "suite {} has no multitask padding (mt80 has)",
            a.suite
        ))
    })?;
    if a.transitions == 0 || a.episode == 0 {
        return Err(CliError::new(
            "--transitions and --episode must be positive",
        ));
    }
    let episodes = a.transitions.div_ceil(a.episode);
    // Each row holds an observation and next observation of the padded width, an action,
    // the reward and flags (f32 / bytes): refuse a dataset the disk cannot hold.
    let row_bytes = (2 * pad.0 + pad.1 + 3) * 4;
    let bytes = successrl_tabular::memory::product(&[episodes, a.episode, row_bytes]);
    check_disk(&a.out, "--transitions", bytes)?;
    let meta = successrl_deep::dataset::synthetic::write(
        &a.out,
        &set.tasks,
        all.len(),
        pad,
        episodes,
        a.episode,
        a.seed,
    )
    .map_err(CliError)?;
    println!(
        "{} episodes, {} transitions of {} tasks in {}",
        meta.episodes,
        meta.transitions,
        set.tasks.len(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn bar(total: usize, unit: &str) -> ProgressBar {
    ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template(&format!(
            "{{bar:30}} {{pos}}/{{len}} {unit} {{msg}} [{{elapsed}} < {{eta}}]"
        ))
        .expect("valid template"),
    )
}

fn run_import(a: &ImportArgs) -> CliResult {
    let task = match (&a.suite, &a.task) {
        (Some(s), Some(t)) => Some(suites::find(s, t).map_err(CliError)?),
        _ => None,
    };
    let req = import::Request {
        format: Format::parse(&a.format).map_err(CliError)?,
        source: a.source.clone(),
        out: a.out.clone(),
        task,
        clip_rewards: a.clip_rewards,
    };
    let bar = bar(0, "episodes");
    let meta = import::run(&req, &mut |p| {
        bar.set_length(p.total as u64);
        bar.set_position(p.episodes as u64);
        bar.set_message(format!("{} transitions", p.transitions));
    })
    .map_err(CliError)?;
    bar.finish_and_clear();
    println!(
        "{} episodes, {} transitions → {}",
        meta.episodes,
        meta.transitions,
        a.out.display()
    );
    if meta.clipped_actions > 0 {
        println!(
            "note: {} action values were outside [-1, 1] and were clipped",
            meta.clipped_actions
        );
    }
    if meta.clipped_rewards > 0 {
        println!(
            "note: {} rewards were outside their task's reward range and were clipped \
             (--clip-rewards)",
            meta.clipped_rewards
        );
    }
    if req.task.is_none() && meta.tasks == 1 {
        println!(
            "note: without --task the rewards were checked for finiteness only; a run checks \
             them against its task's reward range when it loads the data"
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn run_inspect(a: &InspectArgs) -> CliResult {
    let data = Dataset::open(&a.dir).map_err(CliError)?;
    let check = reward_check(&data).map_err(CliError)?;
    print!("{}", describe(&data.meta, &data.summary(), check.as_ref()));
    Ok(ExitCode::SUCCESS)
}

/// The stored rewards against the reward range of the task the dataset names (each
/// episode's MT80 task for multitask data); `None` where it names none.
fn reward_check(data: &Dataset) -> Result<Option<RewardCheck>, String> {
    if data.meta.tasks > 1 {
        let tasks = import::mt80_by_index()?;
        let fallback = tasks[0].reward;
        return Ok(Some(data.check_rewards(|t| {
            tasks.get(t as usize).map_or(fallback, |task| task.reward)
        })));
    }
    match &data.meta.task {
        Some(name) => {
            let range = successrl_deep::env::describe(name)?.reward_range;
            Ok(Some(data.check_rewards(|_| range)))
        }
        None => Ok(None),
    }
}

fn describe(m: &Meta, s: &successrl_deep::dataset::Summary, check: Option<&RewardCheck>) -> String {
    let opt = |x: Option<f64>| x.map_or("-".into(), |v| format!("{v}"));
    let mut out = format!(
        "source        {} {}{}\n\
         episodes      {}\n\
         transitions   {}\n\
         observations  {} floats\n\
         actions       {} floats in [-1, 1] ({} values clipped at import)\n\
         rewards       min {:.6}  max {:.6}  mean {:.6}\n\
         episode steps min {}  mean {:.1}  max {}\n\
         ends          {} terminated, {} truncated\n\
         ref scores    min {}  max {}\n",
        m.source.format,
        m.source.path,
        m.source
            .dataset_id
            .as_ref()
            .map_or(String::new(), |id| format!(" ({id})")),
        m.episodes,
        m.transitions,
        m.obs_dim,
        m.action_dim,
        m.clipped_actions,
        s.reward_min,
        s.reward_max,
        s.reward_mean,
        s.episode_min,
        s.episode_mean,
        s.episode_max,
        s.terminations,
        s.truncations,
        opt(m.source.ref_min_score),
        opt(m.source.ref_max_score),
    );
    if let Some(t) = &m.task {
        out += &format!("task          {t}\n");
    }
    let whose = if m.tasks > 1 {
        "each episode's MT80 task".to_string()
    } else {
        m.task.clone().unwrap_or_default()
    };
    out += &match check {
        None => "reward range  not checked (imported without --task; a run checks its task's \
                 range when it loads the data)\n"
            .to_string(),
        Some(c) => match (&c.non_finite, &c.first_outside) {
            (Some(at), _) => format!(
                "reward range  episode {} step {}: reward {} is not finite (damaged data)\n",
                at.episode, at.step, at.reward
            ),
            (None, None) => format!(
                "reward range  all {} rewards inside the range of {whose} ({} clipped at \
                 import)\n",
                c.checked, m.clipped_rewards
            ),
            (None, Some(at)) => format!(
                "reward range  {} of {} rewards outside the range of {whose}, first episode {} \
                 step {}: {} outside [{}, {}] (a run refuses them unless train.clip_rewards = \
                 true)\n",
                c.outside, c.checked, at.episode, at.step, at.reward, at.range.lo, at.range.hi
            ),
        },
    };
    if let Some(t) = &m.source.relabelled_for {
        out += &format!("relabelled    rewards of {t}\n");
    }
    if m.tasks > 1 {
        let present: Vec<String> = s
            .per_task
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(t, n)| format!("{t}:{n}"))
            .collect();
        out += &format!(
            "tasks         {} of {} slots hold data (index:transitions) {}\n",
            present.len(),
            m.tasks,
            present.join(" ")
        );
    }
    out
}

fn run_collect(a: &CollectArgs) -> CliResult {
    let task: Task = suites::find(&a.suite, &a.task).map_err(CliError)?;
    if a.episodes == 0 {
        return Err(CliError::new("--episodes must be at least 1"));
    }
    let (policy, label) = if a.policy == "random" {
        (Policy::Random, "random".to_string())
    } else {
        let dir = PathBuf::from(&a.policy);
        let device = successrl_deep::backend::device("flex").map_err(CliError)?;
        let (agent, env) = successrl_deep::train::load_agent(&dir, &device).map_err(CliError)?;
        if env != task.env_name() {
            return Err(CliError::new(format!(
                "{}: the run trained on {env}, collection is on {}",
                dir.display(),
                task.env_name()
            )));
        }
        (Policy::Agent(Box::new(agent)), "policy".to_string())
    };
    let format = a.format.clone().unwrap_or_else(|| {
        if task.source == "dmc" {
            "exorl"
        } else {
            "minari"
        }
        .to_string()
    });
    let layout = match format.as_str() {
        "exorl" => Layout::Exorl {
            algorithm: a.name.clone().unwrap_or(label),
        },
        _ => Layout::Minari {
            dataset_id: a
                .name
                .clone()
                .unwrap_or_else(|| format!("successrl/{}/{label}-v0", task.name)),
        },
    };
    let where_ = match &layout {
        Layout::Minari { dataset_id } => a.out.join(dataset_id),
        Layout::Exorl { algorithm } => a.out.join(domain(&task)).join(algorithm),
    };
    let req = collect::Request {
        task: task.clone(),
        policy,
        layout,
        episodes: a.episodes,
        seed: a.seed,
        out: a.out.clone(),
    };
    let bar = bar(a.episodes, "episodes");
    let got = collect::run(&req, None, &mut |e| bar.set_position(e as u64)).map_err(CliError)?;
    bar.finish_and_clear();
    println!(
        "{} episodes, {} steps, mean return {:.2} → {}\nimport with: successrl data import {} \
         --format {format} --suite {} --task {} --out data/{}/{}",
        got.episodes,
        got.steps,
        got.mean_return,
        where_.display(),
        where_.display(),
        task.suite,
        task.name,
        task.suite,
        task.name
    );
    Ok(ExitCode::SUCCESS)
}

/// The dm_control domain of a task id (`walker/run` → walker; TD-MPC2's custom names
/// start with theirs: `walker-run-backwards` → walker).
fn domain(task: &Task) -> String {
    task.id
        .split(['/', '-'])
        .next()
        .unwrap_or(&task.id)
        .to_string()
}
