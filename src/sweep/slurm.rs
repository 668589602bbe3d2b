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
            // Quoted only where it must be, to show a newline or the like.
            let shown = match time.contains(|c: char| c.is_control() || c == ' ') {
                true => format!("{time:?}"),
                false => time.clone(),
            };
            let seconds = parse_time(time).map_err(|why| format!("--time {shown}: {why}"))?;
            if u64::from(self.signal_before) >= seconds {
                return Err(format!(
                    "--signal-before {}: not before --time {time} ({seconds} s); the run \
                     would be told to stop as it starts",
                    self.signal_before
                ));
            }
        }
        // sbatch takes `@SECONDS` up to 65535; 0 would signal the run at the limit itself,
        // with no time left to checkpoint.
        if self.signal_before == 0 || self.signal_before > 65535 {
            return Err(format!(
                "--signal-before {}: must be 1 to 65535 seconds (sbatch's --signal range)",
                self.signal_before
            ));
        }
        match self.max_parallel {
            Some(0) => return Err("--max-parallel: must be at least 1".into()),
            // Slurm keeps the limit in 32 bits, the top two values meaning "unset".
            Some(k) if k >= NO_VAL as usize => {
                return Err(format!("--max-parallel {k}: more than Slurm takes"));
            }
            _ => {}
        }
        match self.cpus_per_run {
            Some(0) => return Err("--cpus-per-run 0: must be at least 1".into()),
            // sbatch sends it in 16 bits, the top two values meaning "unset".
            Some(c) if c >= u32::from(u16::MAX - 1) => {
                return Err(format!(
                    "--cpus-per-run {c}: more than Slurm takes (at most {})",
                    u16::MAX - 2
                ));
            }
            _ => {}
        }
        if let Some(p) = &self.partition {
            // A list of names (`a,b`); no name has a blank.
            if p.is_empty() {
                return Err("--partition: an empty name".into());
            }
            if let Some(c) = p.chars().find(|c| c.is_whitespace()) {
                return Err(format!(
                    "--partition {p:?}: the character {c:?} is in no partition's name"
                ));
            }
        }
        if let Some(m) = &self.mem {
            mem_mib(m).map_err(|why| format!("--mem {m:?}: {why}"))?;
        }
        for a in &self.sbatch_arg {
            let name = option_name(a).ok_or_else(|| {
                format!("--sbatch-arg {a:?}: give one sbatch option, as `--account=rl`")
            })?;
            if let Some(ours) = self.generated().into_iter().find(|o| o.is(&name)) {
                return Err(format!(
                    "--sbatch-arg {a:?}: sets {}, which the job script sets itself{}",
                    ours.long, ours.instead
                ));
            }
        }
        Ok(())
    }

    /// The options the script writes itself, which a `--sbatch-arg` may not set again.
    fn generated(&self) -> Vec<Generated> {
        let g = |long, short, instead| Generated {
            long,
            short,
            instead,
        };
        let mut all = vec![
            g("--job-name", Some('J'), ""),
            g("--array", Some('a'), " (see --max-parallel)"),
            g("--ntasks", Some('n'), ""),
            g("--chdir", Some('D'), " (the launch directory)"),
            g("--workdir", None, " (the launch directory)"),
            g("--output", Some('o'), " (OUT/slurm/N/)"),
            g("--open-mode", None, ""),
            g("--requeue", None, ""),
            g("--no-requeue", None, " (--requeue)"),
            g("--signal", None, " (see --signal-before)"),
        ];
        if self.partition.is_some() {
            all.push(g("--partition", Some('p'), " (from --partition)"));
        }
        if self.time.is_some() {
            all.push(g("--time", Some('t'), " (from --time)"));
        }
        if self.gpus_per_run > 0 {
            all.push(g("--gres", None, " (from --gpus-per-run)"));
            all.push(g("--gpus", Some('G'), " (from --gpus-per-run)"));
        }
        if self.cpus_per_run.is_some() {
            all.push(g("--cpus-per-task", Some('c'), " (from --cpus-per-run)"));
        }
        if self.mem.is_some() {
            // sbatch takes one of the three.
            for long in ["--mem", "--mem-per-cpu", "--mem-per-gpu"] {
                all.push(g(long, None, " (from --mem)"));
            }
        }
        all
    }
}

/// Slurm's "no value" in 32 bits (`NO_VAL`); `INFINITE` is one above.
const NO_VAL: u32 = 0xffff_fffe;

/// An option the job script writes.
struct Generated {
    long: &'static str,
    short: Option<char>,
    /// Where its value comes from, for the refusal.
    instead: &'static str,
}

impl Generated {
    /// Whether the option named `name` (`--long`, or `-x` for a short one) is this one:
    /// sbatch (getopt) also takes a long option by any prefix that names one option.
    fn is(&self, name: &str) -> bool {
        match name.strip_prefix("--") {
            Some(long) => self.long[2..].starts_with(long),
            None => name.chars().nth(1) == self.short,
        }
    }
}

/// The option a `--sbatch-arg` sets: `--long` (before any `=`) or `-x` (after the short
/// flags that take no value, which getopt lets come bundled first); `None` if it is none.
fn option_name(arg: &str) -> Option<String> {
    if let Some(long) = arg.strip_prefix("--") {
        let name = long.split('=').next().unwrap_or("");
        return (!name.is_empty()).then(|| format!("--{name}"));
    }
    let flags = arg.strip_prefix('-')?;
    // sbatch's short options without a value.
    let letter = flags.chars().find(|c| !"HkOsWQvVh".contains(*c));
    match letter {
        Some(c) if c.is_ascii_alphabetic() => Some(format!("-{c}")),
        Some(_) => None,
        None => (!flags.is_empty()).then(|| format!("-{}", &flags[..1])),
    }
}

/// `--mem`'s amount in MiB, read as sbatch reads it (a whole number, then K, M, G or T in
/// either case; M without one); 0 is Slurm's "all of the node's memory".
fn mem_mib(text: &str) -> Result<u64, String> {
    let split = text
        .find(|c: char| !c.is_ascii_digit())
        .unwrap_or(text.len());
    let (digits, unit) = text.split_at(split);
    let malformed = || "not an amount of memory (a whole number, then K, M, G or T)".to_string();
    if digits.is_empty() {
        return Err(malformed());
    }
    let n: u64 = digits
        .parse()
        .map_err(|_| "more than Slurm takes".to_string())?;
    let mib = match unit.to_ascii_uppercase().as_str() {
        "K" => Some(n.div_ceil(1024)),
        "" | "M" => Some(n),
        "G" => n.checked_mul(1 << 10),
        "T" => n.checked_mul(1 << 20),
        _ => return Err(malformed()),
    };
    // Slurm flags per-CPU memory in the top bit of the same 64 bits.
    mib.filter(|m| *m < 1 << 63)
        .ok_or_else(|| "more than Slurm takes".to_string())
}

/// Seconds of a Slurm time limit (`sbatch --time`'s forms), or why it is not one.
fn parse_time(text: &str) -> Result<u64, String> {
    let forms = || "not a Slurm time (MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS)".to_string();
    let too_long = || format!("longer than Slurm's longest limit ({} minutes)", NO_VAL - 1);
    let num = |s: &str| -> Result<u64, String> {
        match !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) {
            true => s.parse().map_err(|_| too_long()),
            false => Err(forms()),
        }
    };
    let (days, rest) = match text.split_once('-') {
        Some((d, rest)) => (Some(num(d)?), rest),
        None => (None, text),
    };
    let parts: Vec<u64> = rest.split(':').map(num).collect::<Result<_, _>>()?;
    let (d, h, m, s) = match (days, parts.as_slice()) {
        (None, [m]) => (0, 0, *m, 0),
        (None, [m, s]) => (0, 0, *m, *s),
        (None, [h, m, s]) => (0, *h, *m, *s),
        (Some(d), [h]) => (d, *h, 0, 0),
        (Some(d), [h, m]) => (d, *h, *m, 0),
        (Some(d), [h, m, s]) => (d, *h, *m, *s),
        _ => return Err(forms()),
    };
    let seconds = d
        .checked_mul(86400)
        .and_then(|x| x.checked_add(h.checked_mul(3600)?))
        .and_then(|x| x.checked_add(m.checked_mul(60)?))
        .and_then(|x| x.checked_add(s))
        .ok_or_else(too_long)?;
    if seconds == 0 {
        return Err(forms());
    }
    // Slurm keeps the limit in minutes, in 32 bits; the top two values mean "unset" and
    // "no limit".
    match seconds.div_ceil(60) < u64::from(NO_VAL) {
        true => Ok(seconds),
        false => Err(too_long()),
    }
}

/// A string for the job script's shell lines: quoted, or refused if not UTF-8 (written
/// lossily, it would name another path).
fn shell_word(what: &str, path: &Path) -> Result<String, String> {
    utf8(what, path).map(shell_quote)
}

fn utf8<'a>(what: &str, path: &'a Path) -> Result<&'a str, String> {
    path.to_str()
        .ok_or_else(|| format!("{what} {}: not UTF-8", path.display()))
}

/// A value for an `#SBATCH` line, written so that sbatch's directive parser (not a
/// shell: it splits at blanks, takes `'…'`, `"…"` and `\x`, and ends the line at `#`) reads
/// it back as this one argument; refused where no writing can: a control character (a
/// newline would start a directive or a shell line of its own) or `packjob`/`hetjob`,
/// which sbatch blanks out or splits the job at wherever they appear in the line.
fn directive_word(what: &str, value: &str) -> Result<String, String> {
    if let Some(c) = value.chars().find(|c| c.is_control()) {
        return Err(format!(
            "{what} {value:?}: the character {c:?} cannot go into an #SBATCH line"
        ));
    }
    let lower = value.to_lowercase();
    if let Some(word) = ["packjob", "hetjob"]
        .into_iter()
        .find(|w| lower.contains(w))
    {
        return Err(format!(
            "{what} {value:?}: sbatch reads `{word}` in an #SBATCH line as a job separator"
        ));
    }
    match value.contains(|c: char| c.is_whitespace() || "'\"\\#".contains(c)) {
        true => Ok(format!(
            "'{}'",
            value.replace('\\', r"\\").replace('\'', r"\'")
        )),
        false => Ok(value.to_string()),
    }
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

/// The sbatch job-array script of `runs`. Every string from outside goes into it quoted
/// for the line that takes it (a shell word, or an `#SBATCH` argument), or is refused.
pub fn script(runs: &[&Run], opts: &SlurmArgs, at: &ScriptPlaces) -> Result<String, String> {
    let indices: Vec<usize> = runs.iter().map(|r| r.index).collect();
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# successrl sweep `{}`: {} runs as one job array, written by `successrl sweep … \
         --launch slurm`.\n# Array index i trains run i of `successrl sweep SPEC --list`, \
         or resumes it from its checkpoint.\n",
        at.name,
        runs.len()
    );
    let mut lines = vec![
        format!("--job-name=successrl-{}", at.name),
        format!("--array={}", array_spec(&indices, opts.max_parallel)),
    ];
    if let Some(p) = &opts.partition {
        lines.push(format!("--partition={}", directive_word("--partition", p)?));
    }
    if let Some(t) = &opts.time {
        lines.push(format!("--time={t}"));
    }
    if opts.gpus_per_run > 0 {
        lines.push(format!("--gres=gpu:{}", opts.gpus_per_run));
    }
    if let Some(c) = opts.cpus_per_run {
        lines.push(format!("--cpus-per-task={c}"));
    }
    if let Some(m) = &opts.mem {
        lines.push(format!("--mem={m}"));
    }
    lines.push("--ntasks=1".into());
    let launch = "the launch directory (the current one)";
    let chdir = directive_word(launch, utf8(launch, at.launch_dir)?)?;
    lines.push(format!("--chdir={chdir}"));
    // sbatch expands `%` patterns in --output (`%%` is a `%`), and expands none at all in a
    // name with a backslash.
    let out = utf8("--out", at.dir)?;
    if out.contains('\\') {
        return Err(format!(
            "--out {out:?}: the character '\\' turns off sbatch's %A_%a in --output"
        ));
    }
    directive_word("--out", out)?;
    let output = directive_word("--out", &format!("{}/%A_%a.out", out.replace('%', "%%")))?;
    lines.push(format!("--output={output}"));
    lines.push("--open-mode=append".into());
    lines.push("--requeue".into());
    lines.push(format!("--signal=B:USR1@{}", opts.signal_before));
    for a in &opts.sbatch_arg {
        lines.push(directive_word("--sbatch-arg", a)?);
    }
    for line in lines {
        s += &format!("#SBATCH {line}\n");
    }
    s += "\n# Array index -> run directory.\ndeclare -A RUNS=(\n";
    for r in runs {
        s += &format!("  [{}]={}\n", r.index, shell_word("run directory", &r.out)?);
    }
    s += ")\n";
    let exe = shell_word("the successrl executable", at.exe)?;
    let spec = shell_word("--out", at.spec)?;
    let root = shell_word("--out", at.root)?;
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
    );
    Ok(s)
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
    let body = script(runs, opts, &places).map_err(CliError)?;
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
            assert_eq!(parse_time(text), Ok(s), "{text}");
        }
        for bad in ["", "1h", "1:2:3:4", "-5", "0", "1-2-3", "a:00", " 5", "5\n"] {
            assert!(
                parse_time(bad).unwrap_err().contains("not a Slurm time"),
                "{bad}"
            );
        }
        // Past u64, or past Slurm's 32-bit minutes.
        for long in [
            "99999999999999999999",
            "4294967295",
            "3000000-0",
            "213503982334601-0",
        ] {
            assert!(parse_time(long).unwrap_err().contains("longest"), "{long}");
        }
        assert!(parse_time("4294967293").is_ok());
    }

    #[test]
    fn memory_is_read_as_sbatch_reads_it() {
        for (text, mib) in [("16G", 16384), ("512", 512), ("512m", 512), ("1T", 1 << 20)] {
            assert_eq!(mem_mib(text), Ok(mib), "{text}");
        }
        assert_eq!(mem_mib("1K"), Ok(1));
        for bad in ["", "-5G", "5X", "G", "1.5G", "16 G", "16GB"] {
            assert!(mem_mib(bad).unwrap_err().contains("not an amount"), "{bad}");
        }
        for big in ["99999999999999999999", "9007199254740992T"] {
            assert!(mem_mib(big).unwrap_err().contains("more than"), "{big}");
        }
    }

    #[test]
    fn sbatch_args_that_set_the_scripts_own_options_are_named() {
        let opts = SlurmArgs {
            mem: Some("1G".into()),
            signal_before: SIGNAL_BEFORE,
            ..SlurmArgs::default()
        };
        let refused = |a: &str| {
            let o = SlurmArgs {
                sbatch_arg: vec![a.into()],
                ..opts.clone()
            };
            o.check().err()
        };
        for (arg, names) in [
            ("--array=0-3", "--array"),
            ("--arr=1", "--array"),
            ("-a1", "--array"),
            ("--output=/tmp/x", "--output"),
            ("-o/tmp/x", "--output"),
            ("--chdir=/", "--chdir"),
            ("-D/", "--chdir"),
            ("-J x", "--job-name"),
            ("-HJx", "--job-name"),
            ("--signal=USR2@5", "--signal"),
            ("--no-requeue", "--no-requeue"),
            ("--mem-per-cpu=1G", "--mem-per-cpu"),
        ] {
            let e = refused(arg).unwrap_or_else(|| panic!("{arg} accepted"));
            assert!(e.contains(names) && !e.contains('\n'), "{arg}: {e}");
        }
        for fine in [
            "--account=rl",
            "--qos=long",
            "-Arl",
            "--time=10",
            "-H",
            "--gres=x",
        ] {
            assert_eq!(refused(fine), None, "{fine}");
        }
        for bad in ["account=rl", "-", "--", "--=x", "-5"] {
            assert!(refused(bad).unwrap().contains("one sbatch option"), "{bad}");
        }
    }

    /// sbatch's directive parser (`_get_argument` in src/sbatch/opt.c): the arguments of
    /// one `#SBATCH` line.
    fn sbatch_words(line: &str) -> Vec<String> {
        // C's isspace, in the C locale.
        let is_space = |c: char| matches!(c, ' ' | '\t'..='\r');
        let (mut words, mut chars) = (Vec::new(), line.chars().peekable());
        loop {
            while chars.next_if(|c| is_space(*c)).is_some() {}
            if chars.peek().is_none() {
                return words;
            }
            let (mut w, mut quote) = (String::new(), None);
            while let Some(c) = chars.next_if(|c| quote.is_some() || !is_space(*c)) {
                match (c, quote) {
                    ('\\', _) => w.extend(chars.next()),
                    (c, Some(q)) if c == q => quote = None,
                    (_, Some(_)) => w.push(c),
                    ('\'' | '"', None) => quote = Some(c),
                    ('#', None) => return words,
                    _ => w.push(c),
                }
            }
            words.push(w);
        }
    }

    #[test]
    fn directive_values_come_back_from_sbatchs_parser_as_one_argument() {
        for value in [
            "/plain/path",
            "/a b/c",
            "/it's/\"q\"",
            "/back\\slash/x",
            "/h#sh # x",
            "/$(id)/`id`;x&&y|z",
            "/no\u{a0}break space",
        ] {
            let word = directive_word("--out", value).unwrap();
            assert_eq!(
                sbatch_words(&format!("--output={word}")),
                [format!("--output={value}")]
            );
        }
        for bad in [
            "/a\nb",
            "/a\rb",
            "/a\tb",
            "/x\u{1b}[0m",
            "/hetjob/x",
            "/PackJob",
        ] {
            let e = directive_word("--out", bad).unwrap_err();
            assert!(e.starts_with("--out ") && !e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn array_lists_compress_consecutive_indices() {
        assert_eq!(array_spec(&[0, 1, 2, 3], Some(2)), "0-3%2");
        assert_eq!(array_spec(&[1, 3, 4, 5, 9], None), "1,3-5,9");
        assert_eq!(array_spec(&[7], None), "7");
    }
}
