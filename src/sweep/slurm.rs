//! `--launch slurm`: a sweep's runs as one Slurm job array, through Slurm's own tools
//! (`sbatch`, `squeue`, `scontrol`), as Hydra's submitit launcher and CleanRL's benchmark
//! utility do; no scheduler of our own.
//!
//! Array index `i` runs `successrl sweep SPEC --index i` (run `i` of `--list`), which
//! trains the run or resumes it from its checkpoint. Runs survive the two ways a cluster
//! ends a job early:
//! - **time limit**: `--signal=B:USR1@S` makes Slurm signal the batch shell `S` seconds
//!   before the limit; the script passes USR1 on, the run checkpoints and ends
//!   (`stop_request`), and the script requeues its own array task, which resumes;
//! - **preemption** (and `scontrol requeue`): Slurm sends SIGTERM to every process of the
//!   job, the run checkpoints and ends, and `--requeue` puts the task back in the queue.
//!
//! A requeued task that finds a writer already on its run is refused by the run lock
//! (`successrl_deep::lock`), so two never write one run. Each submission is kept in
//! `OUT/slurm/N/` (the script, the spec it ran, Slurm's own output per task) and listed in
//! `OUT/slurm/jobs.json`, which `--status` reads with `squeue`.

use super::spec::{Run, Spec, first_line, shell_quote};
use crate::error::CliError;
use clap::Args;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use successrl_deep::durable::{self, Site};

/// The folder of a sweep's submissions, under its root.
pub const SLURM_DIR: &str = "slurm";
/// The submissions' record in [`SLURM_DIR`].
pub const JOBS_FILE: &str = "jobs.json";

/// `--signal-before`'s default: seconds before the limit that a run is told to stop.
const SIGNAL_BEFORE: u32 = 180;

/// The job's resources (with `--launch slurm` and `--resubmit-failed`).
#[derive(Args, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SlurmArgs {
    /// Slurm partition of the job array (default: the cluster's default partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// GPUs of each run (`--gres=gpu:G`); 0 for none.
    #[arg(long, default_value_t = 0)]
    pub gpus_per_run: u32,
    /// CPU cores of each run (`--cpus-per-task`; default: the partition's).
    #[arg(long)]
    pub cpus_per_run: Option<u32>,
    /// Memory of each run (`--mem`, e.g. 16G; default: the partition's).
    #[arg(long)]
    pub mem: Option<String>,
    /// Time limit of each array task, as Slurm writes it (MM, HH:MM:SS, D-HH:MM:SS; default:
    /// the partition's). A run that reaches it is checkpointed and requeued, and goes on.
    #[arg(long)]
    pub time: Option<String>,
    /// Runs at once (`--array=…%K`; default: as many as Slurm gives).
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Seconds before the time limit at which a run is told to checkpoint and requeue
    /// (`--signal=B:USR1@SECONDS`).
    #[arg(long, default_value_t = SIGNAL_BEFORE)]
    pub signal_before: u32,
    /// One more `#SBATCH` option, as sbatch takes it (`--account=rl`, `--qos=long`);
    /// repeatable.
    #[arg(long, value_name = "OPTION")]
    pub sbatch_arg: Vec<String>,
    /// Print the job script and submit nothing.
    #[arg(long)]
    #[serde(skip)]
    pub dry_run: bool,
}

impl SlurmArgs {
    /// Whether any option was given (they mean nothing to `--launch local`).
    pub fn any(&self) -> bool {
        *self
            != Self {
                signal_before: SIGNAL_BEFORE,
                ..Self::default()
            }
    }

    fn check(&self) -> Result<(), String> {
        if let Some(time) = &self.time {
            let seconds = slurm_seconds(time).ok_or_else(|| {
                format!(
                    "--time {time}: not a Slurm time (MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM, \
                     D-HH:MM:SS)"
                )
            })?;
            if u64::from(self.signal_before) >= seconds {
                return Err(format!(
                    "--signal-before {}: not before --time {time} ({seconds} s); the run \
                     would be told to stop as it starts",
                    self.signal_before
                ));
            }
        }
        if self.max_parallel == Some(0) {
            return Err("--max-parallel: must be at least 1".into());
        }
        for (flag, value) in [("--partition", &self.partition), ("--mem", &self.mem)] {
            if value
                .as_ref()
                .is_some_and(|v| v.is_empty() || v.contains(char::is_whitespace))
            {
                return Err(format!("{flag}: an empty value or one with spaces"));
            }
        }
        for a in &self.sbatch_arg {
            if !a.starts_with('-') || a.contains('\n') {
                return Err(format!(
                    "--sbatch-arg {a:?}: give one sbatch option, as `--account=rl`"
                ));
            }
        }
        Ok(())
    }
}

/// Seconds of a Slurm time limit (`sbatch --time`'s forms), `None` if it is not one.
pub fn slurm_seconds(text: &str) -> Option<u64> {
    let num = |s: &str| -> Option<u64> {
        (!s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
            .then(|| s.parse().ok())
            .flatten()
    };
    let (days, rest) = match text.split_once('-') {
        Some((d, rest)) => (Some(num(d)?), rest),
        None => (None, text),
    };
    let parts: Vec<u64> = rest.split(':').map(num).collect::<Option<_>>()?;
    let seconds = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(d), [h]) => d * 86400 + h * 3600,
        (Some(d), [h, m]) => d * 86400 + h * 3600 + m * 60,
        (Some(d), [h, m, s]) => d * 86400 + h * 3600 + m * 60 + s,
        _ => return None,
    };
    (seconds > 0).then_some(seconds)
}

/// One `sbatch` of a sweep, as `jobs.json` keeps it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Submission {
    /// Slurm's id of the job array.
    pub job_id: String,
    /// Its folder (`OUT/slurm/N`): `job.sbatch`, `sweep.toml`, `JOB_INDEX.out`.
    pub dir: PathBuf,
    /// Array index → run directory (the index is the run's place in `--list`).
    pub runs: BTreeMap<usize, PathBuf>,
    pub options: SlurmArgs,
    /// Seconds since the Unix epoch.
    pub submitted: u64,
}

/// The submissions of the sweep under `root` (none before the first).
pub fn submissions(root: &Path) -> Result<Vec<Submission>, String> {
    let path = root.join(SLURM_DIR).join(JOBS_FILE);
    match fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(format!("{}: {e}", path.display())),
    }
}

/// Where a submitted run is in Slurm's queue.
#[derive(Clone, Debug, PartialEq)]
pub struct Queued {
    /// `JOB_INDEX`, as squeue names an array task.
    pub task: String,
    pub running: bool,
    /// squeue's state and reason (`PENDING (Resources)`).
    pub detail: String,
}

/// The queued (pending or running) tasks of `subs`, by run directory, from `squeue`.
pub fn queue(subs: &[Submission]) -> Result<BTreeMap<PathBuf, Queued>, String> {
    let mut found = BTreeMap::new();
    if subs.is_empty() {
        return Ok(found);
    }
    let ours: BTreeMap<&str, &Submission> = subs.iter().map(|s| (s.job_id.as_str(), s)).collect();
    // Every task of this user's jobs, one per line (`-r`: pending arrays expanded too);
    // jobs that have left the queue are simply absent (a `--jobs` list would fail on them).
    let out = tool("squeue", &["--me", "-h", "-r", "-o", "%i|%T|%r"])?;
    for line in out.lines() {
        let fields: Vec<&str> = line.trim().split('|').collect();
        let [id, state, reason] = fields[..] else {
            continue;
        };
        let Some((job, index)) = id.split_once('_') else {
            continue;
        };
        let (Some(sub), Ok(index)) = (ours.get(job), index.parse::<usize>()) else {
            continue;
        };
        let Some(dir) = sub.runs.get(&index) else {
            continue;
        };
        let running = matches!(
            state,
            "RUNNING" | "COMPLETING" | "CONFIGURING" | "STAGE_OUT"
        );
        let detail = match reason {
            "" | "None" => state.to_string(),
            r => format!("{state} ({r})"),
        };
        found.insert(
            dir.clone(),
            Queued {
                task: id.to_string(),
                running,
                detail,
            },
        );
    }
    Ok(found)
}

/// Runs a Slurm command; its output, or a one-line error naming it.
fn tool(name: &str, args: &[&str]) -> Result<String, String> {
    let out = Command::new(name)
        .args(args)
        .output()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => format!(
                "no `{name}` on PATH: run this on a Slurm login node, or use --launch local"
            ),
            _ => format!("{name}: {e}"),
        })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("failed");
        let last = last.trim();
        // Slurm's tools prefix their messages with their name already.
        let last = last.strip_prefix(&format!("{name}: ")).unwrap_or(last);
        return Err(format!("{name}: {last}"));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `--array`'s list: ranges of consecutive indices, with `%K`.
pub fn array_spec(indices: &[usize], max_parallel: Option<usize>) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        parts.push(match j > i {
            true => format!("{}-{}", indices[i], indices[j]),
            false => indices[i].to_string(),
        });
        i = j + 1;
    }
    let mut s = parts.join(",");
    if let Some(k) = max_parallel {
        s.push_str(&format!("%{k}"));
    }
    s
}

/// What the job script needs beside the runs.
pub struct ScriptPlaces<'a> {
    pub exe: &'a Path,
    /// The spec this submission runs (its copy in the submission's folder).
    pub spec: &'a Path,
    pub root: &'a Path,
    /// Where the sweep was launched: relative paths of the spec mean this folder.
    pub launch_dir: &'a Path,
    /// The submission's folder (Slurm's own output per task).
    pub dir: &'a Path,
    pub name: &'a str,
}

/// The sbatch job-array script of `runs`.
pub fn script(runs: &[&Run], opts: &SlurmArgs, at: &ScriptPlaces) -> String {
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let indices: Vec<usize> = runs.iter().map(|r| r.index).collect();
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# successrl sweep `{}`: {} runs as one job array, written by `successrl sweep … \
         --launch slurm`.\n# Array index i trains run i of `successrl sweep SPEC --list`, \
         or resumes it from its checkpoint.\n",
        at.name,
        runs.len()
    );
    let mut opt = |line: String| s += &format!("#SBATCH {line}\n");
    opt(format!("--job-name=successrl-{}", at.name));
    opt(format!(
        "--array={}",
        array_spec(&indices, opts.max_parallel)
    ));
    if let Some(p) = &opts.partition {
        opt(format!("--partition={p}"));
    }
    if let Some(t) = &opts.time {
        opt(format!("--time={t}"));
    }
    if opts.gpus_per_run > 0 {
        opt(format!("--gres=gpu:{}", opts.gpus_per_run));
    }
    if let Some(c) = opts.cpus_per_run {
        opt(format!("--cpus-per-task={c}"));
    }
    if let Some(m) = &opts.mem {
        opt(format!("--mem={m}"));
    }
    opt("--ntasks=1".into());
    opt(format!("--chdir={}", at.launch_dir.display()));
    opt(format!("--output={}/%A_%a.out", at.dir.display()));
    opt("--open-mode=append".into());
    opt("--requeue".into());
    opt(format!("--signal=B:USR1@{}", opts.signal_before));
    for a in &opts.sbatch_arg {
        opt(a.clone());
    }
    s += "\n# Array index -> run directory.\ndeclare -A RUNS=(\n";
    for r in runs {
        s += &format!("  [{}]={}\n", r.index, q(&r.out));
    }
    s += ")\n";
    s += &format!(
        r#"run=${{RUNS[$SLURM_ARRAY_TASK_ID]}}
mkdir -p "$run" || exit 1
echo "$(date -Is) task ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}} on $(hostname) (restart ${{SLURM_RESTART_COUNT:-0}})" >>"$run/train.log"

# The run, its output in the run's train.log. It checkpoints and ends on SIGTERM, which
# Slurm sends every process of the job on a preemption, requeue or cancel (and requeues
# the task itself where it should), and on SIGUSR1, which Slurm sends this shell before
# the time limit (--signal=B:USR1): passed on to the run, after which the task requeues
# itself and, started again, resumes from the checkpoint. The traps only set a flag
# (signals that arrive together can break a trap that does more, bash 5.2).
stop=
trap 'stop=USR1' USR1
trap 'stop=TERM' TERM
{exe} sweep {spec} --out {root} --index "$SLURM_ARRAY_TASK_ID" >>"$run/train.log" 2>&1 &
child=$!
passed=
while kill -0 "$child" 2>/dev/null; do
  wait "$child"
  if [ "$stop" = USR1 ] && [ -z "$passed" ]; then
    kill -USR1 "$child" 2>/dev/null
    passed=1
  fi
done
wait "$child"
status=$?
if [ -n "$passed" ] && [ "$status" = 138 ]; then
  scontrol requeue "${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}"
  exit 0
fi
exit "$status"
"#,
        exe = q(at.exe),
        spec = q(at.spec),
        root = q(at.root),
    );
    s
}

/// Submits `runs` of `spec` (whose text is `text`) as one array under `root`; returns the
/// job id, or with `--dry-run` prints the script and returns `None`.
pub fn submit(
    spec: &Spec,
    text: &str,
    runs: &[&Run],
    root: &Path,
    opts: &SlurmArgs,
) -> Result<Option<String>, CliError> {
    opts.check().map_err(CliError)?;
    let exe = std::env::current_exe().map_err(|e| CliError::new(format!("successrl: {e}")))?;
    let launch_dir = std::env::current_dir().map_err(|e| CliError::new(format!("cwd: {e}")))?;
    let slurm_dir = root.join(SLURM_DIR);
    let mut subs = submissions(root).map_err(CliError)?;
    let dir = slurm_dir.join((subs.len() + 1).to_string());
    let spec_copy = dir.join(super::SPEC_FILE);
    let name = spec_name(spec, &spec_copy);
    let places = ScriptPlaces {
        exe: &exe,
        spec: &spec_copy,
        root,
        launch_dir: &launch_dir,
        dir: &dir,
        name: &name,
    };
    let body = script(runs, opts, &places);
    if opts.dry_run {
        print!("{body}");
        return Ok(None);
    }
    fs::create_dir_all(&dir).map_err(io(&dir))?;
    durable::replace(Site::Run, &spec_copy, text.as_bytes()).map_err(io(&spec_copy))?;
    let script_path = dir.join("job.sbatch");
    durable::replace(Site::Run, &script_path, body.as_bytes()).map_err(io(&script_path))?;
    let out = tool(
        "sbatch",
        &["--parsable", &script_path.display().to_string()],
    )
    .map_err(|e| {
        let _ = fs::remove_dir_all(&dir);
        match (&opts.partition, e.to_lowercase().contains("partition")) {
            (Some(p), true) => CliError::new(format!("--partition {p}: {e}")),
            _ => CliError(e),
        }
    })?;
    // `--parsable` prints `ID` or `ID;CLUSTER`.
    let job_id = out.trim().split(';').next().unwrap_or("").to_string();
    if job_id.is_empty() || !job_id.bytes().all(|b| b.is_ascii_digit()) {
        return Err(CliError::new(format!(
            "sbatch: unexpected output `{}` (expected a job id)",
            first_line(out.trim())
        )));
    }
    subs.push(Submission {
        job_id: job_id.clone(),
        dir,
        runs: runs.iter().map(|r| (r.index, r.out.clone())).collect(),
        options: opts.clone(),
        submitted: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    });
    let jobs = slurm_dir.join(JOBS_FILE);
    let json = serde_json::to_string_pretty(&subs).map_err(|e| CliError::new(e.to_string()))?;
    durable::replace(Site::Run, &jobs, json.as_bytes()).map_err(io(&jobs))?;
    Ok(Some(job_id))
}

fn io(p: &Path) -> impl Fn(std::io::Error) -> CliError + '_ {
    move |e| CliError::new(format!("{}: {e}", p.display()))
}

/// A job name from the spec: its shipped name or its file's stem.
fn spec_name(spec: &Spec, fallback: &Path) -> String {
    let origin = spec.origin();
    let name = origin
        .strip_prefix("sweep ")
        .map(str::to_string)
        .or_else(|| {
            Path::new(origin)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
        })
        .unwrap_or_else(|| fallback.display().to_string());
    name.chars()
        .map(|c| match c.is_ascii_alphanumeric() || "._-".contains(c) {
            true => c,
            false => '-',
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_times_are_read_as_sbatch_reads_them() {
        for (text, s) in [
            ("30", 1800),
            ("01:30", 90),
            ("02:00:00", 7200),
            ("1-0", 86400),
            ("1-02:03", 93780),
            ("2-00:00:10", 172810),
        ] {
            assert_eq!(slurm_seconds(text), Some(s), "{text}");
        }
        for bad in ["", "1h", "1:2:3:4", "-5", "0", "1-2-3", "a:00"] {
            assert_eq!(slurm_seconds(bad), None, "{bad}");
        }
    }

    #[test]
    fn array_lists_compress_consecutive_indices() {
        assert_eq!(array_spec(&[0, 1, 2, 3], Some(2)), "0-3%2");
        assert_eq!(array_spec(&[1, 3, 4, 5, 9], None), "1,3-5,9");
        assert_eq!(array_spec(&[7], None), "7");
    }
}
