//! `successrl sweep --launch slurm` against a real single-node Slurm cluster (munged,
//! slurmctld, slurmd from the distribution's packages, started under a temporary
//! directory by `tests/slurm/cluster.sh` and stopped after). A sweep of 2 rules × 2 seeds
//! of short Pendulum runs is submitted as one job array; one task is requeued mid-run (as
//! a preemption does: SIGTERM to the job, back to the queue) and must end bit-identical
//! to an uninterrupted run; one gets the pre-timeout USR1 in its batch shell and requeues
//! itself; one is cancelled, shows as failed and is resubmitted; `--status` is checked at
//! each stage and `report` reads the result. Nothing is submitted twice.
//!
//! Needs root and the packages `slurmctld slurmd slurm-client munge` (`.ci/run` installs
//! them); where the cluster cannot start, the test fails with the reason. The job script's
//! quoting of hostile paths is also checked without the cluster (`bash -n`, sbatch's
//! directive parsing, and the script run by bash with a stand-in for the binary).

mod common;
use common::{stderr, stdout};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The cluster, stopped when dropped (also when the test fails).
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    // One cluster at a time: they share the daemons' ports. Dropped after `drop` stops it.
    _one: MutexGuard<'static, ()>,
}

static ONE_CLUSTER: Mutex<()> = Mutex::new(());

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/slurm/cluster.sh");

impl Cluster {
    fn start(dir: &Path) -> Self {
        let one = ONE_CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
        let o = Command::new("bash")
            .args([SCRIPT, "start"])
            .arg(dir)
            .output()
            .unwrap();
        let err = stderr(&o);
        assert!(
            o.status.success(),
            "the Slurm test cluster did not start: {}",
            err.lines()
                .find(|l| l.contains("ERROR"))
                .unwrap_or(err.trim())
        );
        let conf = stdout(&o)
            .lines()
            .find_map(|l| l.strip_prefix("export SLURM_CONF="))
            .map(PathBuf::from)
            .expect("cluster.sh prints SLURM_CONF");
        Self {
            dir: dir.to_path_buf(),
            conf,
            _one: one,
        }
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn successrl(&self, args: &[&str]) -> Output {
        self.command(env!("CARGO_BIN_EXE_successrl"))
            .args(args)
            .output()
            .unwrap()
    }

    fn slurm(&self, program: &str, args: &[&str]) -> String {
        let o = self.command(program).args(args).output().unwrap();
        assert!(o.status.success(), "{program} {args:?}: {}", stderr(&o));
        stdout(&o)
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .args([SCRIPT, "stop"])
            .arg(&self.dir)
            .output();
    }
}

/// 2 rules × 2 seeds, long enough (~10 s each) to be caught mid-run.
const SPEC: &str = "suite = \"native\"\ntasks = [\"pendulum\"]\npreset = \"pendulum\"\n\
steps = 6000\nseeds = 2\nout = \"unused\"\n\
set = [\"agent.batch_size=32\", \"agent.actor={width=16,depth=3}\", \
\"agent.critic={width=16,depth=3}\", \"train.random_steps=100\", \"train.eval_every=500\", \
\"train.eval_episodes=1\", \"train.checkpoint_every=1000\"]\n\
[[agents]]\nlabel = \"TD\"\nname = \"td\"\nrule = \"td\"\n\
[[agents]]\nlabel = \"Ps⁺\"\nname = \"psplus\"\nrule = \"psplus\"\n";

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "timed out after {limit:?}: {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn rows(out: &Path) -> usize {
    std::fs::read_to_string(out.join("metrics.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

#[test]
fn a_sweep_runs_as_a_slurm_job_array_survives_preemption_and_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let cluster = Cluster::start(&tmp.path().join("cluster"));
    let spec = tmp.path().join("tiny.toml");
    std::fs::write(&spec, SPEC).unwrap();
    let root = tmp.path().join("runs");
    let (spec_arg, root_arg) = (spec.to_str().unwrap(), root.to_str().unwrap());
    let sweep = |extra: &[&str]| {
        let mut args = vec!["sweep", spec_arg, "--out", root_arg];
        args.extend_from_slice(extra);
        cluster.successrl(&args)
    };
    let run = |i: usize| {
        let list = stdout(&sweep(&["--list"]));
        PathBuf::from(list.lines().nth(i).unwrap().split('\t').nth(4).unwrap())
    };

    // Bad partition: one line, exit 2, nothing recorded.
    let o = sweep(&["--launch", "slurm", "--partition", "nosuch"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("--partition nosuch"), "{}", stderr(&o));

    let o = sweep(&[
        "--launch",
        "slurm",
        "--partition",
        "debug",
        "--max-parallel",
        "2",
        "--time",
        "00:20:00",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.starts_with("submitted job array ") && text.contains("4 of 4 runs"),
        "{text}"
    );
    let job: String = text["submitted job array ".len()..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    let jobs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("slurm/jobs.json")).unwrap())
            .unwrap();
    assert_eq!(jobs[0]["job_id"], job.as_str());
    let script = std::fs::read_to_string(root.join("slurm/1/job.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-3%2"), "{script}");

    // Nothing twice: every run is queued now.
    let o = sweep(&["--launch", "slurm"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("nothing submitted (4 runs: 0 finished, 4 queued)"),
        "{}",
        stdout(&o)
    );
    let o = sweep(&["--status"]);
    assert_eq!(o.status.code(), Some(1));
    let status = stdout(&o);
    assert!(
        status
            .lines()
            .take(4)
            .all(|l| l.contains(" running ") || l.contains(" pending ")),
        "{status}"
    );

    // Preemption: run 0, mid-way, is requeued (SIGTERM to the job, back to the queue).
    let first = run(0);
    wait_until("run 0 evaluates", Duration::from_secs(120), || {
        rows(&first) >= 2
    });
    cluster.slurm("scontrol", &["requeue", &format!("{job}_0")]);
    let log = || std::fs::read_to_string(first.join("train.log")).unwrap_or_default();
    wait_until(
        "run 0 checkpoints on SIGTERM",
        Duration::from_secs(60),
        || log().contains("stopped by SIGTERM at step "),
    );
    let o = sweep(&["--status"]);
    let row0 = stdout(&o).lines().next().unwrap().to_string();
    assert!(
        row0.contains("pending") || row0.contains("running"),
        "{row0}"
    );

    // Time limit: the batch shell of run 1 gets USR1 (as --signal=B:USR1 sends it), the
    // run checkpoints and the task requeues itself.
    let second = run(1);
    wait_until("run 1 evaluates", Duration::from_secs(180), || {
        rows(&second) >= 2
    });
    cluster.slurm(
        "scancel",
        &["--batch", "--signal=USR1", &format!("{job}_1")],
    );
    let log1 = || std::fs::read_to_string(second.join("train.log")).unwrap_or_default();
    wait_until(
        "run 1 checkpoints on SIGUSR1",
        Duration::from_secs(60),
        || log1().contains("stopped by SIGUSR1 at step "),
    );

    // A cancel: no requeue; the run is failed, with the line it ended on.
    let fourth = run(3);
    wait_until("run 3 evaluates", Duration::from_secs(300), || {
        rows(&fourth) >= 2
    });
    cluster.slurm("scancel", &[&format!("{job}_3")]);
    wait_until("run 3 shows as failed", Duration::from_secs(60), || {
        let o = sweep(&["--status"]);
        stdout(&o)
            .lines()
            .nth(3)
            .is_some_and(|l| l.contains(" failed "))
    });
    let status = stdout(&sweep(&["--status"]));
    let row3 = status.lines().nth(3).unwrap();
    assert!(row3.contains("stopped by SIGTERM at step "), "{status}");
    let o = sweep(&["--resubmit-failed"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("1 of 4 runs"), "{}", stdout(&o));

    wait_until("every run finishes", Duration::from_secs(600), || {
        sweep(&["--status"]).status.success()
    });
    let status = stdout(&sweep(&["--status"]));
    assert!(
        status.trim_end().ends_with("4 runs: 4 finished"),
        "{status}"
    );
    for (i, out) in [(0, &first), (1, &second)] {
        let log = std::fs::read_to_string(out.join("train.log")).unwrap();
        assert!(
            log.contains("(restart 1)") && log.contains(": resuming in"),
            "run {i}:\n{log}"
        );
    }

    // Bit-identical to the same runs uninterrupted, here.
    let here = tmp.path().join("here");
    for i in [0, 1, 3] {
        let o = cluster.successrl(&[
            "sweep",
            spec_arg,
            "--out",
            here.to_str().unwrap(),
            "--index",
            &i.to_string(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let name = run(i);
        let rel = name.strip_prefix(&root).unwrap();
        assert_eq!(
            common::reproducible_record(&name),
            common::reproducible_record(&here.join(rel)),
            "run {i}"
        );
    }

    // A real time limit: one long run with a 1-minute limit gets USR1 from Slurm itself
    // (which checks limits every 30 s, so it comes 30–60 s before the end), checkpoints,
    // requeues and finishes over two starts.
    let long = tmp.path().join("long.toml");
    std::fs::write(
        &long,
        SPEC.replace("steps = 6000", "steps = 40000")
            .replace("seeds = 2", "seeds = 1")
            .replace("train.eval_every=500", "train.eval_every=5000")
            .replace(
                "train.checkpoint_every=1000",
                "train.checkpoint_every=20000",
            )
            .split("[[agents]]\nlabel = \"Ps⁺\"")
            .next()
            .unwrap(),
    )
    .unwrap();
    let long_root = tmp.path().join("long");
    let long_args = |extra: &[&str]| {
        let mut args = vec![
            "sweep",
            long.to_str().unwrap(),
            "--out",
            long_root.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        cluster.successrl(&args)
    };
    let o = long_args(&["--launch", "slurm", "--time", "1", "--signal-before", "30"]);
    assert!(o.status.success(), "{}", stderr(&o));
    wait_until(
        "the time-limited run finishes",
        Duration::from_secs(400),
        || long_args(&["--status"]).status.success(),
    );
    let out = PathBuf::from(stdout(&long_args(&["--list"])).split('\t').nth(4).unwrap());
    let log = std::fs::read_to_string(out.join("train.log")).unwrap();
    assert!(
        log.contains("stopped by SIGUSR1 at step ") && log.contains("(restart 1)"),
        "{log}"
    );

    let report = tmp.path().join("report");
    let o = cluster.successrl(&[
        "report",
        root_arg,
        "--out",
        report.to_str().unwrap(),
        "--resamples",
        "200",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(report.join("table-pendulum.md")).unwrap();
    assert!(table.contains("TD") && table.contains("Ps⁺"), "{table}");
    drop(cluster);
}

/// One run, in as few steps as the machinery allows.
const ONE_RUN: &str = "suite = \"native\"\ntasks = [\"pendulum\"]\npreset = \"pendulum\"\n\
seeds = 1\nout = \"unused\"\n[[agents]]\nlabel = \"TD\"\nname = \"td\"\nrule = \"td\"\n";

/// Characters a shell or sbatch would read as syntax.
const HOSTILE: &str = "a b 'q' \"dq\" $(touch PWNED) `touch PWNED`;x & y|z <i >o # 50% \\ \\n";

/// A `--launch slurm --dry-run` script written from hostile places: the binary (a hard
/// link, else a copy) in a folder whose name has a newline too (it only reaches shell
/// lines), the launch directory and `--out` (which reach `#SBATCH` lines, so no newline;
/// `--out` no backslash either, as it turns off sbatch's `%A_%a`).
struct Hostile {
    tmp: tempfile::TempDir,
    exe: PathBuf,
    launch: PathBuf,
    root: PathBuf,
    run: PathBuf,
    script: String,
}

impl Hostile {
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        let bin = tmp.path().join(format!("bin {HOSTILE}\nnext line"));
        let launch = tmp.path().join(format!("launch {HOSTILE}"));
        let root = tmp
            .path()
            .join(format!("runs {}", HOSTILE.replace('\\', "/")));
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::create_dir_all(&launch).unwrap();
        let exe = bin.join("successrl");
        let real = env!("CARGO_BIN_EXE_successrl");
        if std::fs::hard_link(real, &exe).is_err() {
            std::fs::copy(real, &exe).unwrap();
        }
        std::fs::write(launch.join("one.toml"), ONE_RUN).unwrap();
        let root_arg = root.to_str().unwrap();
        let sweep = |extra: &[&str]| {
            let mut args = vec!["sweep", "one.toml", "--out", root_arg];
            args.extend_from_slice(extra);
            Command::new(&exe)
                .args(&args)
                .current_dir(&launch)
                .output()
                .unwrap()
        };
        let o = sweep(&[
            "--launch",
            "slurm",
            "--dry-run",
            "--sbatch-arg=--comment=x 'y' #z",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let list = stdout(&sweep(&["--list"]));
        let run = PathBuf::from(list.split('\t').nth(4).unwrap());
        assert!(run.starts_with(&root), "{list}");
        let script = stdout(&o);
        Self {
            tmp,
            exe,
            launch,
            root,
            run,
            script,
        }
    }

    fn write(&self) -> PathBuf {
        let path = self.tmp.path().join("job.sbatch");
        std::fs::write(&path, &self.script).unwrap();
        path
    }

    /// Puts a stand-in for the binary where the script calls it: it records its
    /// arguments (NUL-separated) and its working directory in `args`.
    fn stand_in(&self) -> PathBuf {
        let record = self.tmp.path().join("args");
        std::fs::remove_file(&self.exe).unwrap(); // the link, not the built binary
        std::fs::write(
            &self.exe,
            format!(
                "#!/bin/sh\n{{ printf '%s\\0' \"$@\"; pwd; }} >'{}'\n",
                record.display()
            ),
        )
        .unwrap();
        let mode = std::os::unix::fs::PermissionsExt::from_mode(0o755);
        std::fs::set_permissions(&self.exe, mode).unwrap();
        record
    }

    /// What the stand-in recorded: the arguments, then the working directory.
    fn recorded(record: &Path) -> (Vec<String>, String) {
        let text = std::fs::read_to_string(record).unwrap();
        let mut parts: Vec<String> = text.split('\0').map(str::to_string).collect();
        let cwd = parts.pop().unwrap();
        (parts, cwd.trim_end_matches('\n').to_string())
    }

    fn expected_args(&self) -> Vec<String> {
        let spec = self.root.join("slurm/1/sweep.toml");
        ["sweep", spec.to_str().unwrap(), "--out"]
            .iter()
            .map(|s| s.to_string())
            .chain([
                self.root.to_str().unwrap().into(),
                "--index".into(),
                "0".into(),
            ])
            .collect()
    }

    /// No `$(…)` or backquote of any name ran.
    fn nothing_injected(&self) {
        for dir in [self.tmp.path(), &self.launch, &self.root] {
            assert!(!dir.join("PWNED").exists(), "{}", dir.display());
        }
    }
}

/// sbatch's directive parser (`_get_argument` in src/sbatch/opt.c): the arguments of the
/// `#SBATCH` lines, which stop at the first shell line.
fn sbatch_arguments(script: &str) -> Vec<String> {
    let is_space = |c: char| matches!(c, ' ' | '\t'..='\r');
    let mut words = Vec::new();
    for line in script.lines().skip(1) {
        let Some(rest) = line.strip_prefix("#SBATCH") else {
            match line.trim_start().starts_with('#') || line.trim().is_empty() {
                true => continue,
                false => break,
            }
        };
        let mut chars = rest.chars().peekable();
        'line: loop {
            while chars.next_if(|c| is_space(*c)).is_some() {}
            if chars.peek().is_none() {
                break;
            }
            let (mut w, mut quote) = (String::new(), None);
            while let Some(c) = chars.next_if(|c| quote.is_some() || !is_space(*c)) {
                match (c, quote) {
                    ('\\', _) => w.extend(chars.next()),
                    (c, Some(q)) if c == q => quote = None,
                    (_, Some(_)) => w.push(c),
                    ('\'' | '"', None) => quote = Some(c),
                    ('#', None) => {
                        words.push(w);
                        break 'line;
                    }
                    _ => w.push(c),
                }
            }
            words.push(w);
        }
    }
    words
}

/// The directives a script with hostile places must come back with.
fn check_directives(h: &Hostile) {
    let args = sbatch_arguments(&h.script);
    let want = [
        format!("--chdir={}", h.launch.display()),
        format!(
            "--output={}/slurm/1/%A_%a.out",
            h.root.display().to_string().replace('%', "%%")
        ),
        "--comment=x 'y' #z".to_string(),
    ];
    for w in &want {
        assert!(args.contains(w), "{w:?} not in {args:?}\n{}", h.script);
    }
    assert!(
        args.iter().all(|a| a.starts_with("--")),
        "{args:?}\n{}",
        h.script
    );
}

#[test]
fn hostile_paths_are_quoted_in_the_job_script() {
    let h = Hostile::new();
    let path = h.write();
    let o = Command::new("bash").arg("-n").arg(&path).output().unwrap();
    assert!(o.status.success(), "bash -n: {}\n{}", stderr(&o), h.script);
    check_directives(&h);

    // Run by bash (as the array task 0 that sbatch would start in the launch directory),
    // the script calls the binary with the paths intact, and writes the run's log.
    let record = h.stand_in();
    let o = Command::new("bash")
        .arg(&path)
        .current_dir(&h.launch)
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("SLURM_ARRAY_JOB_ID", "7")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}\n{}", stderr(&o), h.script);
    let (args, cwd) = Hostile::recorded(&record);
    assert_eq!(args, h.expected_args(), "{}", h.script);
    assert_eq!(cwd, h.launch.to_str().unwrap());
    let log = std::fs::read_to_string(h.run.join("train.log")).unwrap();
    assert!(log.contains("task 7_0 on "), "{log}");
    h.nothing_injected();

    // Where no quoting helps, one line naming the item, exit 2, nothing written.
    let spec = h.launch.join("one.toml");
    for (bad, why) in [("a\nb", "\\n"), ("a\\b", "'\\'"), ("x-hetjob", "hetjob")] {
        let out = h.tmp.path().join(bad);
        let o = Command::new(env!("CARGO_BIN_EXE_successrl"))
            .args(["sweep", spec.to_str().unwrap(), "--out"])
            .arg(&out)
            .args(["--launch", "slurm", "--dry-run"])
            .output()
            .unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{out:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with("error: --out ") && err.contains(why),
            "{err}"
        );
        assert!(stdout(&o).is_empty(), "{}", stdout(&o));
    }
    let newline = h.tmp.path().join("launch\nhere");
    std::fs::create_dir(&newline).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(["sweep", spec.to_str().unwrap(), "--out"])
        .arg(h.tmp.path().join("fine"))
        .args(["--launch", "slurm", "--dry-run"])
        .current_dir(&newline)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("launch directory") && err.contains("\\n"),
        "{err}"
    );
}

#[test]
fn slurm_takes_the_job_script_of_hostile_paths() {
    let h = Hostile::new();
    let tmp = tempfile::tempdir().unwrap();
    let cluster = Cluster::start(&tmp.path().join("cluster"));
    let path = h.write();
    cluster.slurm("sbatch", &["--test-only", path.to_str().unwrap()]);

    // Submitted, with the stand-in: the task starts in the launch directory, Slurm's
    // output goes to OUT/slurm/1/, and the binary gets its paths intact.
    std::fs::create_dir_all(h.root.join("slurm/1")).unwrap();
    let record = h.stand_in();
    let job = cluster.slurm("sbatch", &["--parsable", path.to_str().unwrap()]);
    let job = job.trim().split(';').next().unwrap().to_string();
    let slurm_out = h.root.join(format!("slurm/1/{job}_0.out"));
    wait_until("the task runs the binary", Duration::from_secs(60), || {
        std::fs::read_to_string(&record).is_ok_and(|t| t.ends_with('\n'))
    });
    assert!(slurm_out.exists(), "{}", slurm_out.display());
    let (args, cwd) = Hostile::recorded(&record);
    assert_eq!(args, h.expected_args(), "{}", h.script);
    assert_eq!(cwd, h.launch.to_str().unwrap());
    assert!(h.run.join("train.log").exists());
    h.nothing_injected();
    drop(cluster);
}
