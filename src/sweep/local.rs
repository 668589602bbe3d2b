//! Training a sweep's runs on this machine: `--launch local` (or `--run`) trains the
//! missing and unfinished ones, `--jobs` at a time, each as a child `successrl train`
//! with its output in the run's `train.log`; `--index I` trains run I in this process
//! (what each Slurm array task calls).

use super::spec::{Run, State, state};
use crate::error::{CliError, CliResult};
use crate::train::{TrainArgs, compose, run_train};
use clap::Parser;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use successrl_deep::stop_request;

/// Trains the runs that are not finished, `jobs` at a time (see [`run_queue`]); `--run`
/// again resumes stopped ones.
pub fn execute(runs: &[Run], jobs: usize) -> CliResult {
    let exe = std::env::current_exe().map_err(|e| CliError::new(format!("successrl: {e}")))?;
    stop_request::install().map_err(CliError)?;
    let todo: Vec<(&Run, State)> = runs
        .iter()
        .map(|r| (r, state(r)))
        .filter(|(_, s)| *s != State::Finished)
        .collect();
    println!(
        "{} runs: {} finished, {} to train ({} to resume), {jobs} at a time",
        runs.len(),
        runs.len() - todo.len(),
        todo.len(),
        todo.iter().filter(|(_, s)| *s == State::Unfinished).count()
    );
    let end = run_queue(
        &todo,
        jobs,
        |(run, _)| format!("{}/{} {} seed {}", run.suite, run.task, run.agent, run.seed),
        |(run, state)| (train_command(&exe, run, *state), run.out.clone()),
    );
    if let Some(sig) = end.stopped {
        eprintln!(
            "stopped by {}: the running runs saved checkpoints; `successrl sweep … --run` \
             again resumes them",
            stop_request::name(sig)
        );
        return Ok(ExitCode::from(stop_request::exit_code(sig)));
    }
    if end.failed == 0 {
        println!("all {} runs finished", runs.len());
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "error: {} of {} runs failed; each run's train.log has its output, and \
             `successrl sweep … --run` again retries them",
            end.failed,
            todo.len()
        );
        Ok(ExitCode::from(1))
    }
}

/// How a queue of runs ended.
pub(crate) struct QueueEnd {
    /// The stop signal that ended it early.
    pub stopped: Option<i32>,
    /// Runs that failed (each printed with its error).
    pub failed: usize,
}

/// Runs `items` `jobs` at a time, each as the child process `command(item)` (the
/// command, and the directory whose `train.log` takes its output, see [`run_logged`]).
/// Prints a line as each starts and ends, so a log file shows the progress. A stop
/// signal (Ctrl-C, SIGTERM) goes on to the running children, which checkpoint and end,
/// and no new one starts. [`stop_request::install`] must have run.
pub(crate) fn run_queue<T: Sync>(
    items: &[T],
    jobs: usize,
    what: impl Fn(&T) -> String + Sync,
    command: impl Fn(&T) -> (Command, PathBuf) + Sync,
) -> QueueEnd {
    let queue = Mutex::new(items.iter().enumerate());
    let failed = Mutex::new(0usize);
    let total = items.len();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(total.max(1)) {
            scope.spawn(|| {
                loop {
                    if stop_request::requested().is_some() {
                        break;
                    }
                    let next = queue.lock().expect("queue").next();
                    let Some((i, item)) = next else { break };
                    let what = what(item);
                    println!("[{}/{total}] start  {what}", i + 1);
                    let started = Instant::now();
                    let (cmd, dir) = command(item);
                    match run_logged(cmd, &dir) {
                        Ok(Outcome::Finished) => println!(
                            "[{}/{total}] done   {what} ({:.0} s)",
                            i + 1,
                            started.elapsed().as_secs_f64()
                        ),
                        Ok(Outcome::Stopped) => println!("[{}/{total}] stopped {what}", i + 1),
                        Err(e) => {
                            println!("[{}/{total}] FAILED {what}: {e}", i + 1);
                            *failed.lock().expect("failures") += 1;
                        }
                    }
                }
            });
        }
    });
    QueueEnd {
        stopped: stop_request::requested(),
        failed: failed.into_inner().expect("failures"),
    }
}

enum Outcome {
    Finished,
    /// Ended by a stop signal after its checkpoint.
    Stopped,
}

fn train_command(exe: &Path, run: &Run, state: State) -> Command {
    let mut cmd = Command::new(exe);
    cmd.arg("train").args(&run.args);
    if state == State::Unfinished {
        cmd.arg("--resume");
    }
    cmd
}

/// Runs `cmd` with its output appended to `dir/train.log`, passing a stop request on to
/// it; a failure is the log's last `error:` line (or its last line) with the log's path.
fn run_logged(mut cmd: Command, dir: &Path) -> Result<Outcome, String> {
    fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let log_path = dir.join("train.log");
    let log = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| format!("{}: {e}", log_path.display()))?;
    let err = log
        .try_clone()
        .map_err(|e| format!("{}: {e}", log_path.display()))?;
    let program = cmd.get_program().to_string_lossy().into_owned();
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| format!("{program}: {e}"))?;
    // A stop signal sent to this process alone (`kill`, a scheduler) goes on to the
    // child once; Ctrl-C reaches both, and the child's second signal would end it at once.
    let mut forwarded = false;
    let status = loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        if let (Some(sig), false) = (stop_request::requested(), forwarded) {
            if sig != libc::SIGINT {
                // SAFETY: a signal to our own child, not yet waited for.
                unsafe { libc::kill(child.id() as i32, sig) };
            }
            forwarded = true;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if status.success() {
        return Ok(Outcome::Finished);
    }
    if stop_request::requested().is_some()
        && status
            .code()
            .is_some_and(|c| stop_request::SIGNALS.iter().any(|&s| c == 128 + s))
    {
        return Ok(Outcome::Stopped);
    }
    let text = fs::read_to_string(&log_path).unwrap_or_default();
    let last = text
        .lines()
        .rev()
        .find(|l| l.starts_with("error:"))
        .or_else(|| text.lines().last())
        .unwrap_or("(no output)");
    Err(format!("{last} (log: {})", log_path.display()))
}

/// `--index I`: trains run `I` of the list in this process, or resumes it from its
/// checkpoint, or says that it is finished. Paths are made absolute and the run's
/// directory becomes the working directory (where a Slurm task's files belong).
pub fn run_index(runs: &[Run], index: usize) -> CliResult {
    let run = runs.get(index).ok_or_else(|| {
        CliError::new(format!(
            "--index {index}: the sweep has {} runs (0 to {})",
            runs.len(),
            runs.len().saturating_sub(1)
        ))
    })?;
    let what = format!(
        "run {index}: {}/{} {} seed {}",
        run.suite, run.task, run.agent, run.seed
    );
    let state = state(run);
    if state == State::Finished {
        println!("{what} is finished ({})", run.out.display());
        return Ok(ExitCode::SUCCESS);
    }
    let cwd = std::env::current_dir().map_err(|e| CliError::new(format!("cwd: {e}")))?;
    let mut args = absolute_paths(&run.args, &cwd);
    if state == State::Unfinished {
        args.push("--resume".into());
    }
    let parse = |args: &[String]| {
        TrainArgs::try_parse_from(std::iter::once("train".to_string()).chain(args.iter().cloned()))
            .map_err(|e| {
                CliError::new(format!(
                    "{what}: {}",
                    super::spec::first_line(&e.to_string())
                ))
            })
    };
    // A dataset path from the preset or a resumed run's config, made absolute too.
    if let Some(data) = compose(&parse(&args)?)?.config.train.offline_data {
        let path = PathBuf::from(&data);
        if path.is_relative() {
            args.extend([
                "--offline-data".into(),
                cwd.join(path).display().to_string(),
            ]);
        }
    }
    let parsed = parse(&args)?;
    fs::create_dir_all(&run.out)
        .and_then(|()| std::env::set_current_dir(&run.out))
        .map_err(|e| CliError::new(format!("{}: {e}", run.out.display())))?;
    println!(
        "{what}: {} in {}",
        match state {
            State::Unfinished => "resuming",
            _ => "starting",
        },
        run.out.display()
    );
    run_train(&parsed)
}

/// `train` arguments with the values of `--out` and `--offline-data` absolute (from
/// `cwd`).
fn absolute_paths(args: &[String], cwd: &Path) -> Vec<String> {
    let mut out = Vec::with_capacity(args.len());
    let mut path_next = false;
    for a in args {
        out.push(match path_next && Path::new(a).is_relative() {
            true => cwd.join(a).display().to_string(),
            false => a.clone(),
        });
        path_next = a == "--out" || a == "--offline-data";
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_of_a_task_are_absolute() {
        let args: Vec<String> = [
            "--rule",
            "td",
            "--offline-data",
            "data/x",
            "--out",
            "/r/a",
            "--seed",
            "1",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            absolute_paths(&args, Path::new("/home/u")),
            [
                "--rule",
                "td",
                "--offline-data",
                "/home/u/data/x",
                "--out",
                "/r/a",
                "--seed",
                "1"
            ]
        );
    }
}
