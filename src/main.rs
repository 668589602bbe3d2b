//! `successrl`: the command-line interface of the success-function toolkit.
//!
//! Exit status: 0 on success, 1 when `verify` finds a failing check, 2 on bad input
//! (with a one-line `error:` message naming the file and the offending item).

mod ablate;
mod bench;
mod calibrate;
mod data;
mod error;
mod plot;
mod report;
mod run_groups;
mod sweep;
mod tasks;
mod theory;
mod train;

use clap::{Parser, Subcommand};
use error::CliError;
use std::path::PathBuf;
use std::process::ExitCode;
use theory::{generate, solve, targets, verify};

/// mimalloc keeps freed memory for reuse; glibc's malloc unmaps burn-flex's large
/// intermediate tensors and page-faults them back in on every update (Cargo.toml).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "successrl",
    version,
    about = "Success functions for off-policy RL: exact theory, targets and benchmarks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Exact V^π, P^π(s⁺|·), Q^π, P^π(s⁺|·,·) of an MDP file and the Theorem 4.4 error.
    Solve {
        /// MDP JSON file (format: the book, "The tabular laboratory").
        mdp: PathBuf,
        /// Print JSON instead of tables.
        #[arg(long)]
        json: bool,
    },
    /// Run every theorem check on random MDPs; exit 1 if any fails.
    Verify {
        /// Number of random MDPs.
        #[arg(long, default_value_t = 200)]
        mdps: usize,
        /// Seed of the random MDPs (and of every Monte Carlo draw).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Compute value-learning targets for the transitions of a CSV file.
    Targets(targets::TargetsArgs),
    /// Run a grid of tabular experiments from a TOML config (resumable).
    Ablate {
        /// Experiment config (see notebooks/ and configs/tabular/).
        config: PathBuf,
        /// Output folder (default `figures/<name>/`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// A key of the experiment file, dotted (`--set seeds=5 --set run.steps=2000
        /// --set grid.rule=["td","psplus"]`); repeatable; values are TOML.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Train a deep SAC-style agent with one value-learning rule (resumable).
    Train(train::TrainArgs),
    /// The runs of one of the paper's tables from a sweep spec: list them, or train them.
    Sweep(sweep::SweepArgs),
    /// Offline datasets: import (Minari, ExORL, TD-MPC2), inspect, collect.
    #[command(subcommand)]
    Data(data::DataCommand),
    /// List the benchmark tasks (dimensions, episode length, reward range, dataset).
    Tasks(tasks::TasksArgs),
    /// Tables 4–6 and Figures 2–4 (bootstrap CIs) from a directory of training runs.
    Report(report::ReportArgs),
    /// A run's critic as success probabilities against Monte Carlo targets of its own
    /// rollouts: bias, RMSE, reliability diagram, expected calibration error.
    Calibrate(calibrate::CalibrateArgs),
    /// Write a Garnet or grid-world MDP as MDP JSON.
    Generate(generate::GenerateArgs),
    /// Figures: learning curves of any runs, and the β-KL targets (no run needed).
    #[command(subcommand)]
    Plot(plot::PlotCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// The CLI reference as Markdown, from these definitions (the book's
    /// `docs/src/reference/cli.md` is this output; `make docs` rewrites it).
    #[command(hide = true)]
    HelpMarkdown,
    /// A man page for every command (`successrl.1`, `successrl-train.1`, …) into DIR.
    #[command(hide = true)]
    HelpMan {
        /// Folder for the pages (made if missing).
        out: PathBuf,
    },
}

/// The generated CLI reference (`successrl help-markdown`).
fn cli_reference() -> String {
    let options = clap_markdown::MarkdownOptions::new()
        .title("CLI reference".into())
        .show_footer(false);
    clap_markdown::help_markdown_custom::<Cli>(&options)
}

/// `successrl help-man DIR`: clap_mangen's pages for the command and every subcommand.
fn man_pages(out: &std::path::Path) -> error::CliResult {
    use clap::CommandFactory;
    let fail = |e: std::io::Error| CliError::new(format!("{}: {e}", out.display()));
    std::fs::create_dir_all(out).map_err(fail)?;
    clap_mangen::generate_to(Cli::command(), out).map_err(fail)?;
    println!("wrote man pages to {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    // `successrl tasks | head`: end quietly when the reader goes away, as Unix tools do,
    // instead of panicking on the broken pipe (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    // Which LayerNorm, dense products and optimiser step the agents run (the fused
    // operations or burn's composed ones), for every command: implementation choices, not
    // hyper-parameters.
    let choices = [
        &successrl_deep::layer_norm::CHOICE,
        &successrl_deep::dense::CHOICE,
        &successrl_deep::multi_tensor::CHOICE,
    ];
    if let Err(message) = choices.iter().try_for_each(|c| c.read_environment()) {
        eprintln!("error: {message}");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Solve { mdp, json } => solve::run(&mdp, json),
        Command::Verify { mdps, seed, json } => verify::run(mdps, seed, json),
        Command::Targets(args) => targets::run(&args),
        Command::Ablate {
            config,
            out,
            jobs,
            set,
        } => ablate::run_ablation(&config, &set, out, jobs),
        Command::Train(args) => train::run_train(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Data(cmd) => data::run(&cmd),
        Command::Tasks(args) => tasks::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Generate(args) => generate::run(&args),
        Command::Plot(cmd) => plot::run(&cmd),
        Command::Bench(cmd) => bench::run(&cmd),
        Command::HelpMarkdown => {
            print!("{}", cli_reference());
            Ok(ExitCode::SUCCESS)
        }
        Command::HelpMan { out } => man_pages(&out),
    };
    match result {
        Ok(code) => code,
        Err(CliError(message)) => {
            eprintln!("error: {message}");
            ExitCode::from(2)
        }
    }
}
