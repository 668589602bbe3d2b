//! `successrl train`: one deep run (config, metrics, checkpoints, resume) with a progress
//! bar showing updates/s, the time left and the last returns on a terminal, and one plain
//! line per evaluation otherwise.

use crate::error::{CliError, CliResult};
use clap::{ArgGroup, Parser};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use successrl_deep::config::{self, Config};
use successrl_deep::env::suites;
use successrl_deep::multitask::{self, MultitaskSpec, TaskSet};
use successrl_deep::train::{Progress, RunOptions, RunSpec, Video, run_with};

/// `Parser` as well as a subcommand's arguments: a sweep checks its runs' commands by
/// parsing them.
#[derive(Parser)]
#[command(name = "train", group(ArgGroup::new("which").args(["task", "tasks"])))]
pub struct TrainArgs {
    /// Value-learning rule.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(successrl_deep::agent::RULES))]
    rule: String,
    /// Native environment (pendulum), when no --suite is given.
    #[arg(long, default_value = "pendulum", conflicts_with = "suite")]
    env: String,
    /// Benchmark suite (d4rl, exorl, mt80; `successrl tasks` lists them), run on the
    /// real simulator through the bridge (needs `make setup`).
    #[arg(long, requires = "which")]
    suite: Option<String>,
    /// Task of --suite (e.g. halfcheetah, walker-run, mw-reach).
    #[arg(long, requires = "suite", conflicts_with = "tasks")]
    task: Option<String>,
    /// One multitask agent on a task set of --suite, offline: `all`, `mt30` (MT80's 30
    /// DeepMind-Control tasks) or `NAME,NAME,…` (at least two).
    #[arg(long, requires = "suite")]
    tasks: Option<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Base preset (configs/deep/): pendulum (small networks, online; the CPU default for
    /// every environment), or d4rl, exorl, mt80 (the paper's Tables 1–3).
    #[arg(long, default_value = "pendulum")]
    preset: String,
    /// TOML file whose keys override the preset's (any subset; see configs/deep/).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override train.total_steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Override train.offline_data (a dataset directory from `successrl data import`).
    #[arg(long)]
    offline_data: Option<PathBuf>,
    /// Compute backend: flex (CPU, default), ndarray, cuda, tch, tch-cuda (builds with the
    /// ndarray, cuda and tch features).
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Run directory (default runs/ENV/RULE/seedSEED).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in --out from its latest checkpoint.
    #[arg(long)]
    resume: bool,
    /// Record the first episode of every N-th evaluation (the first included) to
    /// RUN/videos/step_STEP.mp4 (simulator tasks; needs EGL or OSMesa, see README).
    #[arg(long, value_name = "N")]
    video: Option<String>,
    /// Config keys set on the command line, over the preset and --config:
    /// `agent.batch_size=64 train.eval_every=500` (values are TOML; bare words are strings).
    #[arg(value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

pub fn run_train(args: &TrainArgs) -> CliResult {
    let (config, env, set) = compose(args)?;
    let video = match &args.video {
        Some(n) => Some(Video::every(n.parse().map_err(|_| {
            CliError::new(format!(
                "--video {n}: expected a whole number of evaluations ≥ 1"
            ))
        })?)),
        None => None,
    };
    if video.is_some() && set.is_some() {
        return Err(CliError::new(
            "--video: multitask runs (--tasks) record no videos; train one --task to record",
        ));
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/{env}/{}/seed{}", args.rule, args.seed)));
    let device = successrl_deep::backend::device(&args.backend).map_err(CliError)?;
    let total = config.train.total_steps;
    // Off a terminal (nohup, a scheduler, CI) a bar draws nothing and would hide the
    // evaluation lines: print one plain line per evaluation to stdout instead.
    let plain = !std::io::stderr().is_terminal();
    let bar = match plain {
        true => ProgressBar::hidden(),
        false => ProgressBar::new(total as u64).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} steps {msg} [{elapsed}]")
                .expect("valid template"),
        ),
    };
    let mut speed = Speed::after(config.train.random_steps);
    let mut show = |p: &Progress| {
        bar.set_position(p.step as u64);
        let (rate, eta) = speed.at(p.step, p.total);
        let last = p.last_return.map_or("-".into(), |r| format!("{r:.1}"));
        bar.set_message(format!("{rate}, ETA {eta}, last return {last}"));
        if let Some(e) = &p.eval {
            let success = match e.eval_success.is_nan() {
                true => String::new(),
                false => format!("  success {:.2}", e.eval_success),
            };
            let line = format!(
                "step {:>8}/{}  {:<7} eval return {:>9.2} ± {:<7.2}{success}  critic loss {:.4}  α {:.4}  {rate}  ETA {eta}",
                e.step,
                p.total,
                e.phase,
                e.eval_return,
                e.eval_return_std,
                e.critic_loss,
                e.temperature
            );
            match plain {
                true => println!("{line}"),
                false => bar.println(line),
            }
        }
    };
    let (seed, stop_after) = (args.seed, None);
    let summary = match set {
        Some(set) => {
            let spec = MultitaskSpec {
                config,
                set,
                seed,
                out: out.clone(),
                device,
                stop_after,
            };
            multitask::run(&spec, args.resume, &mut show)
        }
        None => {
            let spec = RunSpec {
                config,
                env,
                seed,
                out: out.clone(),
                device,
                stop_after,
            };
            run_with(&spec, args.resume, &RunOptions { video }, &mut show)
        }
    }
    .map_err(CliError)?;
    bar.finish_and_clear();
    match summary.last_eval {
        Some(e) => println!(
            "{} steps; final eval return {:.2} ± {:.2}; metrics in {}",
            summary.steps,
            e.eval_return,
            e.eval_return_std,
            out.join("metrics.csv").display()
        ),
        None => println!("{} steps; run in {}", summary.steps, out.display()),
    }
    Ok(ExitCode::SUCCESS)
}

/// Updates per second and the time left, measured from the end of the random warm-up
/// (whose steps cost no update and would make both look far better than they are).
struct Speed {
    warmup: usize,
    since: Option<(std::time::Instant, usize)>,
}

impl Speed {
    fn after(warmup: usize) -> Self {
        Self {
            warmup,
            since: None,
        }
    }

    /// `("123 updates/s", "0:04:10")` at `step` of `total`; dashes until measured.
    fn at(&mut self, step: usize, total: usize) -> (String, String) {
        if self.since.is_none() && step >= self.warmup {
            self.since = Some((std::time::Instant::now(), step));
        }
        let rate = self.since.and_then(|(t, s)| {
            let r = step.saturating_sub(s) as f64 / t.elapsed().as_secs_f64();
            (r.is_finite() && r > 0.0).then_some(r)
        });
        match rate {
            Some(r) => {
                let left = (total.saturating_sub(step) as f64 / r).round() as u64;
                let eta = format!("{}:{:02}:{:02}", left / 3600, left / 60 % 60, left % 60);
                (format!("{r:.0} updates/s"), eta)
            }
            None => ("- updates/s".into(), "-".into()),
        }
    }
}

/// The run's config and environment name from the flags: the preset, then one layer of the
/// --config file's keys, --offline-data and the KEY=VALUE overrides (checked together, so
/// an offline protocol in the file may take its data from the flag), then --rule, the
/// task's discount, --steps and the backend's matmul precision.
pub fn compose(args: &TrainArgs) -> Result<(Config, String, Option<TaskSet>), CliError> {
    let mut config = Config::preset(&args.preset).map_err(CliError)?;
    // The file's keys and --offline-data go over the preset in one layer, so the checks
    // see them together (an offline protocol in the file needs the data of the flag).
    let mut layer = toml::Table::new();
    let mut origin = "--offline-data".to_string();
    let mut file_text = None;
    if let Some(path) = &args.config {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| CliError::new(format!("{name}: cannot read: {e}")))?;
        layer =
            toml::from_str(&text).map_err(|e| CliError(config::toml_error(&name, &text, &e)))?;
        origin = name;
        file_text = Some(text);
    }
    let assigned = config::assignments(&args.overrides).map_err(CliError)?;
    if !assigned.is_empty() {
        origin = match &args.config {
            Some(path) => format!("{} and the command line", path.display()),
            None => "the command line".into(),
        };
    }
    config::merge(&mut layer, assigned);
    if let Some(path) = &args.offline_data {
        let train = layer
            .entry("train")
            .or_insert_with(|| toml::Table::new().into());
        if let Some(t) = train.as_table_mut() {
            t.insert("offline_data".into(), path.display().to_string().into());
        }
    }
    if !layer.is_empty() {
        let text = toml::to_string(&layer).map_err(|e| CliError::new(e.to_string()))?;
        config = config.with_overrides(&text, &origin).map_err(|e| {
            // A key of the user's file: say on which of its lines.
            let line = file_text.as_deref().and_then(|file| {
                let rest = e.strip_prefix(&format!("{origin}: "))?;
                let line = config::line_of(file, config::key_in(rest)?)?;
                Some(format!("{origin}: line {line}: {rest}"))
            });
            CliError(line.unwrap_or(e))
        })?;
    }
    config.agent.rule = args.rule.clone();
    let mut set = None;
    let env = match (&args.suite, &args.task) {
        (Some(suite), None) => {
            let names = args.tasks.as_deref().unwrap_or("all");
            let tasks = TaskSet::parse(suite, names).map_err(CliError)?;
            if config.agent.task_discount {
                return Err(CliError::new(
                    "agent.task_discount: a multitask run has one γ (agent.gamma) for its tasks",
                ));
            }
            let name = tasks.env_name();
            set = Some(tasks);
            name
        }
        (Some(suite), Some(task)) => {
            let task = suites::find(suite, task).map_err(CliError)?;
            let gamma = config.agent.discount_on(task.discount);
            if gamma != config.agent.gamma {
                // agent.task_discount: TD-MPC2's per-task rule from the episode length.
                eprintln!(
                    "agent.gamma = {gamma} (the task discount of {})",
                    task.env_name()
                );
                config.agent.gamma = gamma;
            }
            task.env_name()
        }
        _ => args.env.clone(),
    };
    if let Some(steps) = args.steps {
        config.train.total_steps = steps;
    }
    config.agent.matmul_precision = config.agent.matmul_precision.resolved(&args.backend);
    config
        .validate()
        .map_err(|e| CliError::new(format!("--rule/--steps: {e}")))?;
    Ok((config, env, set))
}
