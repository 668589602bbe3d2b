//! `successrl sweep SPEC`: the runs that make one of the paper's tables, from a sweep spec
//! (module `spec`). `--list` prints them; `--launch local` (or `--run`) trains the missing
//! and unfinished ones here; `--launch slurm` submits them as one Slurm job array (module
//! `slurm`); `--status` says where each stands (module `status`); `--index I` trains run
//! I in this process, which is what each array task runs.
//!
//! Each run lives in `OUT/SUITE/TASK/AGENT/seedK`; launching leaves the spec beside them as
//! `OUT/sweep.toml`, from which `successrl report` takes the agents' labels and column order.

pub(crate) mod local;
mod slurm;
pub mod spec;
mod status;

pub use spec::{Run, SPEC_FILE, Spec};

use crate::error::{CliError, CliResult};
use crate::train::{TrainArgs, compose};
use clap::{Args, Parser};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_deep::lock::RunLock;

#[derive(Args)]
pub struct SweepArgs {
    /// Sweep spec: a TOML file, or a shipped one (embedded, pendulum-reward-scale,
    /// pendulum-multitask, paper-d4rl, paper-exorl, paper-mt80; see configs/sweeps/).
    spec: String,
    /// Print one line per run: suite, task, agent label, seed, run directory and its
    /// `successrl train` command, tab-separated.
    #[arg(long, conflicts_with_all = ["run", "launch", "status", "index", "resubmit_failed"])]
    list: bool,
    /// With --list: a JSON array of {suite, task, agent, seed, out, command}.
    #[arg(long, requires = "list")]
    json: bool,
    /// The same as --launch local.
    #[arg(long, conflicts_with_all = ["launch", "status", "index", "resubmit_failed"])]
    run: bool,
    /// Train the runs that are missing or unfinished (resuming those): `local`, here,
    /// --jobs at a time; `slurm`, as one sbatch job array (the Slurm options below).
    #[arg(long, value_parser = ["local", "slurm"], conflicts_with_all = ["status", "index"])]
    launch: Option<String>,
    /// Runs trained at once by --launch local.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Root of the run directories (default: the spec's `out`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Per run: finished, running, pending, failed (with the failure's first line) or not
    /// submitted, from the run directories and squeue; exits 0 when all are finished.
    #[arg(long, conflicts_with_all = ["index", "resubmit_failed"])]
    status: bool,
    /// Submit the runs whose Slurm task ended unfinished again (as --launch slurm, with
    /// the last submission's options unless given).
    #[arg(long, conflicts_with = "index")]
    resubmit_failed: bool,
    /// Train run I of --list in this process, or resume it from its checkpoint (what each
    /// Slurm array task runs).
    #[arg(long, value_name = "I")]
    index: Option<usize>,
    #[command(flatten)]
    slurm: slurm::SlurmArgs,
}

pub fn run(args: &SweepArgs) -> CliResult {
    let (spec, text) = Spec::load(&args.spec).map_err(CliError)?;
    let given_root = args.out.clone().unwrap_or_else(|| PathBuf::from(&spec.out));
    if args.list {
        let runs = spec.runs(Some(&given_root)).map_err(CliError)?;
        return list(&runs, args.json);
    }
    let launch = match (args.run, args.launch.as_deref()) {
        (true, _) => Some("local"),
        (false, l) => l,
    };
    let slurm_wanted = launch == Some("slurm") || args.resubmit_failed;
    if args.slurm.any() && !slurm_wanted {
        return Err(CliError::new(
            "the Slurm options (--partition, --time, …) go with --launch slurm or \
             --resubmit-failed",
        ));
    }
    if let Some(index) = args.index {
        let root = absolute(&given_root)?;
        let runs = spec.runs(Some(&root)).map_err(CliError)?;
        return local::run_index(&runs, index);
    }
    if args.status {
        let runs = spec.runs(Some(&given_root)).map_err(CliError)?;
        return status::print(&runs, &given_root);
    }
    if slurm_wanted {
        let root = absolute(&given_root)?;
        let runs = spec.runs(Some(&root)).map_err(CliError)?;
        return launch_slurm(&spec, &text, &runs, &root, args);
    }
    if launch != Some("local") {
        return Err(CliError::new(
            "sweep: say --list, --launch local (or --run), --launch slurm, --status or \
             --resubmit-failed",
        ));
    }
    if args.jobs == 0 {
        return Err(CliError::new("--jobs must be at least 1"));
    }
    let runs = spec.runs(Some(&given_root)).map_err(CliError)?;
    write_spec(&given_root, &text)?;
    local::execute(&runs, args.jobs)
}

fn list(runs: &[Run], json: bool) -> CliResult {
    if json {
        let json = serde_json::to_string_pretty(&runs).map_err(|e| CliError(e.to_string()))?;
        println!("{json}");
    } else {
        for r in runs {
            println!(
                "{}\t{}\t{}\t{}\t{}\t{}",
                r.suite,
                r.task,
                r.agent,
                r.seed,
                r.out.display(),
                r.command
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn absolute(path: &Path) -> Result<PathBuf, CliError> {
    std::path::absolute(path).map_err(|e| CliError::new(format!("{}: {e}", path.display())))
}

/// `OUT/sweep.toml`, from which `report` takes the labels and column order.
fn write_spec(root: &Path, text: &str) -> Result<(), CliError> {
    fs::create_dir_all(root).map_err(|e| CliError::new(format!("{}: {e}", root.display())))?;
    let path = root.join(SPEC_FILE);
    fs::write(&path, text).map_err(|e| CliError::new(format!("{}: {e}", path.display())))
}

/// `--launch slurm` and `--resubmit-failed`: checks the runs already on disk against the
/// spec, leaves out the finished and the queued ones (never a second writer for a run),
/// and submits the rest as one array.
fn launch_slurm(spec: &Spec, text: &str, runs: &[Run], root: &Path, args: &SweepArgs) -> CliResult {
    let mut opts = args.slurm.clone();
    if !opts.dry_run && !on_path("sbatch") {
        return Err(CliError::new(
            "--launch slurm: no `sbatch` on PATH (run this on a Slurm login node, or use \
             --launch local)",
        ));
    }
    let subs = slurm::submissions(root).map_err(CliError)?;
    if args.resubmit_failed
        && !args.slurm.any()
        && let Some(last) = subs.last()
    {
        opts = last.options.clone();
    }
    // One launcher at a time per sweep: two could both see a run as unsubmitted.
    let slurm_dir = root.join(slurm::SLURM_DIR);
    let _lock = match opts.dry_run {
        true => None,
        false => {
            fs::create_dir_all(&slurm_dir)
                .map_err(|e| CliError::new(format!("{}: {e}", slurm_dir.display())))?;
            Some(RunLock::acquire(&slurm_dir).map_err(CliError)?)
        }
    };
    for run in runs
        .iter()
        .filter(|r| spec::state(r) != spec::State::Missing)
    {
        agrees_with_its_directory(run)?;
    }
    let standings = status::standings(runs, root).map_err(CliError)?;
    let todo: Vec<&Run> = runs
        .iter()
        .zip(&standings)
        .filter(|(_, s)| match args.resubmit_failed {
            true => matches!(s, status::Standing::Failed(_)),
            false => !(s.queued() || **s == status::Standing::Finished),
        })
        .map(|(r, _)| r)
        .collect();
    let count = |f: fn(&status::Standing) -> bool| standings.iter().filter(|s| f(s)).count();
    let (finished, queued) = (
        count(|s| *s == status::Standing::Finished),
        count(status::Standing::queued),
    );
    if todo.is_empty() {
        let what = match args.resubmit_failed {
            true => "no failed run",
            false => "every run is finished or queued",
        };
        println!(
            "{what}: nothing submitted ({} runs: {finished} finished, {queued} queued)",
            runs.len()
        );
        return Ok(ExitCode::SUCCESS);
    }
    if !opts.dry_run {
        write_spec(root, text)?;
    }
    opts.dry_run = args.slurm.dry_run;
    if let Some(job) = slurm::submit(spec, text, &todo, root, &opts)? {
        println!(
            "submitted job array {job}: {} of {} runs ({finished} finished, {queued} already \
             queued); `successrl sweep {} --out {} --status` follows them",
            todo.len(),
            runs.len(),
            args.spec,
            root.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A run already on disk must be the one the spec describes: its stored rule, seed,
/// environment and agent settings (what `train --resume` refuses to change).
fn agrees_with_its_directory(run: &Run) -> Result<(), CliError> {
    let args = std::iter::once("train".to_string())
        .chain(run.args.iter().cloned())
        .chain(std::iter::once("--resume".into()));
    let parsed = TrainArgs::try_parse_from(args).map_err(|e| CliError::new(e.to_string()))?;
    compose(&parsed)
        .map_err(|e| e.0)
        .and_then(|c| successrl_deep::train::check_same_agent(&run.out, &c.config))
        .map_err(|e| {
            CliError::new(format!(
                "{}: this run exists with another config than the spec's ({e}); give the \
                 sweep another --out, or remove the run",
                run.out.display(),
            ))
        })
}

fn on_path(name: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|paths| {
        std::env::split_paths(&paths).any(|dir| {
            let p = dir.join(name);
            p.metadata().is_ok_and(|m| {
                m.is_file()
                    && std::os::unix::fs::PermissionsExt::mode(&m.permissions()) & 0o111 != 0
            })
        })
    })
}
