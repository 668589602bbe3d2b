//! `--status`: where each run of a sweep stands — finished, running, pending, failed
//! (with the failure's first line) or not submitted — from the run directories and, for
//! the runs a Slurm submission holds, `squeue`.

use super::slurm::{self, Queued, Submission};
use super::spec::{Run, State, last_metrics_step, state};
use crate::error::{CliError, CliResult};
use std::fs;
use std::path::Path;
use std::process::ExitCode;
use successrl_deep::run::files;

/// Where one run stands.
#[derive(Clone, Debug, PartialEq)]
pub enum Standing {
    Finished,
    Running(Queued),
    Pending(Queued),
    /// Submitted, out of the queue, not finished: the failure's first line.
    Failed(String),
    /// In no submission (a local sweep's runs, or new ones): missing or unfinished.
    NotSubmitted,
}

impl Standing {
    pub fn word(&self) -> &'static str {
        match self {
            Self::Finished => "finished",
            Self::Running(_) => "running",
            Self::Pending(_) => "pending",
            Self::Failed(_) => "failed",
            Self::NotSubmitted => "not submitted",
        }
    }

    /// Whether Slurm holds it now (submitting it again would make a second writer).
    pub fn queued(&self) -> bool {
        matches!(self, Self::Running(_) | Self::Pending(_))
    }
}

/// Every run's standing, in list order.
pub fn standings(runs: &[Run], root: &Path) -> Result<Vec<Standing>, String> {
    let subs = slurm::submissions(root)?;
    let queue = slurm::queue(&subs)?;
    Ok(runs
        .iter()
        .map(|run| {
            if state(run) == State::Finished {
                return Standing::Finished;
            }
            if let Some(q) = queue.get(&run.out) {
                return match q.running {
                    true => Standing::Running(q.clone()),
                    false => Standing::Pending(q.clone()),
                };
            }
            match last_submission(&subs, run) {
                Some(sub) => Standing::Failed(failure_line(run, sub)),
                None => Standing::NotSubmitted,
            }
        })
        .collect())
}

fn last_submission<'a>(subs: &'a [Submission], run: &Run) -> Option<&'a Submission> {
    subs.iter()
        .rev()
        .find(|s| s.runs.get(&run.index) == Some(&run.out))
}

/// The first line of why a submitted run ended unfinished: its `failure.txt`, the last
/// error or stop line of its `train.log`, or the end of Slurm's output for the task
/// (a time limit or a cancel that killed it before it could say anything).
fn failure_line(run: &Run, sub: &Submission) -> String {
    if let Ok(text) = fs::read_to_string(run.out.join(files::FAILURE))
        && let Some(line) = text.lines().find(|l| !l.trim().is_empty())
    {
        return line.trim().to_string();
    }
    let last_matching = |path: &Path, keep: &dyn Fn(&str) -> bool| {
        fs::read_to_string(path).ok().and_then(|t| {
            t.lines()
                .rev()
                .map(str::trim)
                .find(|l| keep(l))
                .map(str::to_string)
        })
    };
    let said = |l: &str| l.starts_with("error:") || l.starts_with("stopped by ");
    if let Some(line) = last_matching(&run.out.join("train.log"), &said) {
        return line;
    }
    let slurm_out = sub.dir.join(format!("{}_{}.out", sub.job_id, run.index));
    if let Some(line) = last_matching(&slurm_out, &|l: &str| !l.is_empty()) {
        return line;
    }
    match last_metrics_step(&run.out.join(files::METRICS_CSV)) {
        Some(step) => format!(
            "ended at step {step}/{} with nothing logged",
            run.total_steps
        ),
        None => "ended before its first evaluation with nothing logged".into(),
    }
}

/// Prints one line per run and a count per standing. Exits 0 when every run is finished,
/// 1 otherwise, so a script can wait for a sweep (`until successrl sweep S --status
/// >/dev/null; do sleep 600; done`).
pub fn print(runs: &[Run], root: &Path) -> CliResult {
    let all = standings(runs, root).map_err(|e| CliError::new(format!("--status: {e}")))?;
    let width = runs
        .iter()
        .map(|r| r.suite.len() + r.task.len() + 1)
        .max()
        .unwrap_or(0);
    let agent_width = runs
        .iter()
        .map(|r| r.agent.chars().count())
        .max()
        .unwrap_or(0);
    for (run, s) in runs.iter().zip(&all) {
        let progress = last_metrics_step(&run.out.join(files::METRICS_CSV))
            .map(|step| format!("step {step}/{}", run.total_steps));
        let detail = match s {
            Standing::Finished => progress.unwrap_or_default(),
            Standing::Running(q) | Standing::Pending(q) => {
                let at = progress.map(|p| format!("{p}, ")).unwrap_or_default();
                format!("{at}job {} {}", q.task, q.detail)
            }
            Standing::Failed(line) => line.clone(),
            Standing::NotSubmitted => match (state(run), progress) {
                (State::Unfinished, Some(p)) => format!("unfinished, {p}"),
                (State::Unfinished, None) => "unfinished".into(),
                _ => "missing".into(),
            },
        };
        println!(
            "{:>4}  {:<width$}  {:<agent_width$}  seed {:<3} {:<13} {detail}",
            run.index,
            format!("{}/{}", run.suite, run.task),
            run.agent,
            run.seed,
            s.word(),
        );
    }
    let count = |w: &str| all.iter().filter(|s| s.word() == w).count();
    let words = ["finished", "running", "pending", "failed", "not submitted"];
    let counts: Vec<String> = words
        .iter()
        .map(|w| (w, count(w)))
        .filter(|(_, n)| *n > 0)
        .map(|(w, n)| format!("{n} {w}"))
        .collect();
    println!("{} runs: {}", runs.len(), counts.join(", "));
    Ok(match count("finished") == runs.len() {
        true => ExitCode::SUCCESS,
        false => ExitCode::from(1),
    })
}
