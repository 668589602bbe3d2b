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
use successrl_deep::env::{EnvOptions, suites};
use successrl_deep::run::files;
use successrl_deep::stop_request;
use successrl_deep::task_set::TaskSet;
use successrl_deep::train::{
    MultitaskSpec, Progress, RunOptions, RunSpec, Video, run_tasks, run_with,
};

/// `Parser` as well as a subcommand's arguments: a sweep checks its runs' commands by
/// parsing them.
#[derive(Parser)]
#[command(name = "train", group(ArgGroup::new("which").args(["task", "tasks"])))]
pub struct TrainArgs {
    /// Value-learning rule (with --resume: the run's, from its config.toml).
    #[arg(long, required_unless_present = "resume",
          value_parser = clap::builder::PossibleValuesParser::new(successrl_deep::agent::RULES))]
    rule: Option<String>,
    /// Environment when no --suite is given: pendulum (native), gymnasium:ID (any
    /// registered gymnasium id) or python:MODULE:CLASS (a gymnasium.Env class), the last
    /// two through the simulator bridge with --reward-range [default: pendulum].
    #[arg(long, conflicts_with = "suite")]
    env: Option<String>,
    /// Module imported before an own --env is built (a name on PYTHONPATH or a .py path),
    /// e.g. the package that registers its gymnasium ids.
    #[arg(long, conflicts_with = "suite")]
    env_module: Option<String>,
    /// Bounds LO,HI on every step's reward of an own --env (Ps⁺ maps rewards to success
    /// probabilities through them, Definition 4.3).
    #[arg(
        long,
        value_name = "LO,HI",
        allow_hyphen_values = true,
        conflicts_with = "suite"
    )]
    reward_range: Option<String>,
    /// Agent steps per episode of an own --env (default: its gymnasium max_episode_steps).
    #[arg(long, conflicts_with = "suite")]
    episode_steps: Option<usize>,
    /// Benchmark suite (d4rl, exorl, mt80; `successrl tasks` lists them), run on the
    /// real simulator through the bridge (needs `make setup`); or `native` with --tasks.
    #[arg(long, requires = "which")]
    suite: Option<String>,
    /// Task of --suite (e.g. halfcheetah, walker-run, mw-reach).
    #[arg(long, requires = "suite", conflicts_with = "tasks")]
    task: Option<String>,
    /// One multitask agent on a task set of --suite: `all`, `mt30` (MT80's 30
    /// DeepMind-Control tasks) or `NAME,NAME,…` (at least two), offline on its dataset;
    /// with `--suite native`, native environments (`pendulum-r0.01,pendulum-m2-r100`)
    /// trained online, each in its own reward bounds.
    #[arg(long, requires = "suite")]
    tasks: Option<String>,
    /// Seeds the networks, the replay sampling and the episodes [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// Base preset (configs/deep/): pendulum (small networks, online; the CPU default for
    /// every environment), or d4rl, exorl, mt80 (the paper's Tables 1–3) [default:
    /// pendulum]. With --resume the run's config.toml is the base; a preset given then
    /// must agree with its agent.
    #[arg(long)]
    preset: Option<String>,
    /// TOML file whose keys override the preset's (any subset; see configs/deep/).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override train.total_steps (with --resume: run on to this step).
    #[arg(long)]
    steps: Option<usize>,
    /// Override train.offline_data (a dataset directory from `successrl data import`).
    #[arg(long)]
    offline_data: Option<PathBuf>,
    #[arg(long, default_value = "flex", help = backend_help(), value_parser = backend_name)]
    backend: String,
    /// Run directory [default: runs/ENV/RULE/seedSEED].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in --out from its latest checkpoint, with the config, environment
    /// and seed stored there (flags may change `[train]` keys, e.g. --steps; a flag that
    /// contradicts the run is refused).
    #[arg(long)]
    resume: bool,
    /// A config key, dotted (`--set agent.batch_size=64 --set train.eval_every=500`), over
    /// the preset and --config; repeatable. Values are TOML (`agent.actor={width=64,depth=2}`);
    /// bare words are strings. Checked like the file's keys.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Write no TensorBoard event files in RUN/tb (log.tensorboard = false).
    #[arg(long)]
    no_tensorboard: bool,
    /// Also log every metrics row to Weights & Biases (log.wandb = true; needs `wandb` in
    /// the simulator venv; WANDB_PROJECT, WANDB_NAME, WANDB_MODE=offline as usual).
    #[arg(long)]
    wandb: bool,
    /// Record the first episode of every N-th evaluation (the first included) to
    /// RUN/videos/step_STEP.mp4 (simulator tasks; needs EGL or OSMesa; the book, "The deep runner").
    #[arg(long, value_name = "N")]
    video: Option<String>,
    /// The same as --set, without the flag.
    #[arg(value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

/// `--backend`'s help: the backends of this build only.
fn backend_help() -> String {
    format!(
        "Compute backend: {} (flex is the CPU; others are the cargo features ndarray, \
         cuda, tch)",
        successrl_deep::backend::COMPILED.join(", ")
    )
}

/// A backend of this build, or the one-line reason why not (e.g. which feature it needs).
fn backend_name(name: &str) -> Result<String, String> {
    match successrl_deep::backend::COMPILED.contains(&name) {
        true => Ok(name.to_string()),
        false => successrl_deep::backend::device(name).map(|_| name.to_string()),
    }
}

/// A composed run: what `train` starts or resumes.
pub struct Composed {
    pub config: Config,
    /// The run's environment name (`pendulum`, `suite/task`, `suite/set`).
    pub env: String,
    /// The task set of a multitask run.
    pub tasks: Option<TaskSet>,
    pub seed: u64,
    pub out: PathBuf,
    /// What an own environment needs (module, reward range, episode length).
    pub env_options: EnvOptions,
}

pub fn run_train(args: &TrainArgs) -> CliResult {
    let Composed {
        config,
        env,
        tasks,
        seed,
        out,
        env_options,
    } = compose(args)?;
    let video = match &args.video {
        Some(n) => Some(Video::every(n.parse().map_err(|_| {
            CliError::new(format!(
                "--video {n}: expected a whole number of evaluations ≥ 1"
            ))
        })?)),
        None => None,
    };
    if video.is_some() && tasks.is_some() {
        return Err(CliError::new(
            "--video: multitask runs (--tasks) record no videos; train one --task to record",
        ));
    }
    let device = successrl_deep::backend::device(&args.backend).map_err(CliError)?;
    // SIGTERM (preemption), SIGUSR1 (Slurm's pre-timeout signal) and Ctrl-C checkpoint
    // the run where it is and end it; a second Ctrl-C ends it at once.
    stop_request::install().map_err(CliError)?;
    let total = config.train.total_steps;
    let t = &config.train;
    let warmup_only = matches!(
        t.protocol,
        config::Protocol::Online | config::Protocol::Rlpd
    ) && t.total_steps <= t.random_steps;
    let warmup = t.random_steps;
    let missing = first_missing(&out);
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
    let stop_after = None;
    let summary = match tasks {
        Some(set) => {
            let spec = MultitaskSpec {
                config,
                set,
                seed,
                out: out.clone(),
                device,
                stop_after,
            };
            run_tasks(&spec, args.resume, &mut show)
        }
        None => {
            let spec = RunSpec {
                config,
                env,
                env_options,
                seed,
                out: out.clone(),
                device,
                stop_after,
            };
            run_with(&spec, args.resume, &RunOptions { video }, &mut show)
        }
    }
    .map_err(|e| {
        // A start that failed (unknown task, no simulator, bad data) leaves no empty run
        // directory behind; a run that wrote anything keeps it (failure.txt says why).
        if let Some(top) = &missing {
            remove_if_empty(&out, top);
        }
        CliError(e)
    })?;
    bar.finish_and_clear();
    if let Some(sig) = summary.stopped_by {
        // Off a terminal this is the last line of the log: where the run stands.
        println!(
            "stopped by {} at step {}/{total}: checkpoint saved; `successrl train --resume \
             --out {}` continues it",
            stop_request::name(sig),
            summary.steps,
            out.display()
        );
        return Ok(ExitCode::from(stop_request::exit_code(sig)));
    }
    match summary.last_eval {
        Some(e) => println!(
            "{} steps; final eval return {:.2} ± {:.2}; metrics in {}",
            summary.steps,
            e.eval_return,
            e.eval_return_std,
            out.join(files::METRICS_CSV).display()
        ),
        None => println!("{} steps; run in {}", summary.steps, out.display()),
    }
    if warmup_only {
        eprintln!(
            "warning: train.total_steps = {total} is within the random warm-up \
             (train.random_steps = {warmup}): no update was made, and the final return is a \
             uniform-random policy's"
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The outermost folder of `path` (itself included) that does not exist yet.
fn first_missing(path: &std::path::Path) -> Option<PathBuf> {
    let mut top = None;
    for p in path.ancestors() {
        if p.as_os_str().is_empty() || p.exists() {
            break;
        }
        top = Some(p.to_path_buf());
    }
    top
}

/// Removes `out` and its parents up to `top` where they hold nothing (but the run's lock
/// file): only ever empty folders, never a sibling run's (a sweep starts runs side by side).
fn remove_if_empty(out: &std::path::Path, top: &std::path::Path) {
    let lock = out.join(successrl_deep::lock::LOCK_FILE);
    let only_lock = std::fs::read_dir(out)
        .map(|entries| entries.flatten().all(|e| e.path() == lock))
        .unwrap_or(false);
    if !only_lock {
        return;
    }
    let _ = std::fs::remove_file(&lock);
    for dir in out.ancestors() {
        if std::fs::remove_dir(dir).is_err() || dir == top {
            break;
        }
    }
}

/// An own environment's options from --env-module, --reward-range and --episode-steps.
pub fn env_options(args: &TrainArgs) -> Result<EnvOptions, CliError> {
    Ok(EnvOptions {
        env_module: args.env_module.clone(),
        reward_range: match &args.reward_range {
            Some(text) => Some(EnvOptions::parse_reward_range(text).map_err(CliError)?),
            None => None,
        },
        episode_steps: args.episode_steps,
    })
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

/// The run from the flags. A fresh run: the preset, then one layer of the --config file's
/// keys, --offline-data and the --set/KEY=VALUE overrides (checked together, so an offline
/// protocol in the file may take its data from the flag), then --rule, the task's discount,
/// --steps and the backend's matmul precision. A resumed run: the same layer over the
/// run's stored config.toml (its identity), with env and seed from its run.json; a flag
/// that names another rule, environment, seed or preset agent is refused.
pub fn compose(args: &TrainArgs) -> Result<Composed, CliError> {
    let stored = match args.resume {
        true => Some(Stored::read(args)?),
        false => None,
    };
    let base = match (&stored, &args.preset) {
        (Some(run), _) => run.config.clone(),
        (None, preset) => {
            Config::preset(preset.as_deref().unwrap_or("pendulum")).map_err(CliError)?
        }
    };
    let mut config = with_layer(base, args)?;
    let rule = match (&args.rule, &stored) {
        (Some(rule), _) => rule.clone(),
        (None, Some(run)) => run.config.agent.rule.to_string(),
        (None, None) => unreachable!("clap requires --rule without --resume"),
    };
    config.agent.rule = rule.parse().map_err(CliError)?;
    let seed = match (args.seed, &stored) {
        (Some(seed), Some(run)) if seed != run.seed => {
            return Err(CliError::new(format!(
                "--seed {seed}: {} is seed {} (a new seed is a new run: choose another --out)",
                run.json_path.display(),
                run.seed
            )));
        }
        (seed, run) => seed.or(run.as_ref().map(|r| r.seed)).unwrap_or(0),
    };
    let named = args.env.is_some() || args.suite.is_some();
    let mut tasks = None;
    let env = match (&stored, named) {
        // The stored run's environment; with --resume alone the task set is rebuilt from
        // its name.
        (Some(run), false) => {
            if run.multitask {
                let (suite, label) = run.env.split_once('/').unwrap_or((&run.env, ""));
                tasks = Some(TaskSet::parse(suite, label).map_err(CliError)?);
            }
            run.env.clone()
        }
        _ => {
            let (env, set) = environment(args, &mut config)?;
            if let Some(run) = stored.as_ref().filter(|run| run.env != env) {
                return Err(CliError::new(format!(
                    "the flags name env {env}, but {} is env {} (drop --env/--suite/--task \
                     to resume it)",
                    run.json_path.display(),
                    run.env
                )));
            }
            tasks = set;
            env
        }
    };
    if stored.is_none() {
        expand_data_path(&mut config, args)?;
    }
    if let Some(steps) = args.steps {
        config.train.total_steps = steps;
    }
    config.log.tensorboard &= !args.no_tensorboard;
    config.log.wandb |= args.wandb;
    config.agent.matmul_precision = config.agent.matmul_precision.resolved(&args.backend);
    config
        .validate()
        .map_err(|e| CliError::new(format!("--rule/--steps: {e}")))?;
    if let (Some(run), Some(preset)) = (&stored, &args.preset) {
        // The preset is not the base of a resumed run; it only has to agree with it.
        let mut fresh = with_layer(Config::preset(preset).map_err(CliError)?, args)?;
        fresh.agent.rule = config.agent.rule;
        fresh.agent.gamma = config.agent.gamma;
        fresh.agent.matmul_precision = fresh.agent.matmul_precision.resolved(&args.backend);
        if let Some((key, v, ours)) = fresh
            .agent
            .first_difference(&config.agent)
            .map_err(CliError)?
        {
            return Err(CliError::new(format!(
                "--preset {preset}: its agent.{key} = {v}, but {} has {}",
                run.config_path.display(),
                ours.map_or("nothing".into(), |x| x.to_string())
            )));
        }
    }
    // Each own-environment flag given on resume must agree with run.json (the run checks).
    let flags = env_options(args)?;
    let env_options = match &stored {
        Some(run) => EnvOptions {
            env_module: flags.env_module.or(run.env_options.env_module.clone()),
            reward_range: flags.reward_range.or(run.env_options.reward_range),
            episode_steps: flags.episode_steps.or(run.env_options.episode_steps),
        },
        None => flags,
    };
    let out = match (&args.out, &stored) {
        (Some(out), _) => out.clone(),
        (None, Some(run)) => run.out.clone(),
        (None, None) => default_out(&env, &rule, seed),
    };
    Ok(Composed {
        config,
        env,
        tasks,
        seed,
        out,
        env_options,
    })
}

/// `runs/ENV/RULE/seedSEED`, a run's directory when --out is not given.
fn default_out(env: &str, rule: &str, seed: u64) -> PathBuf {
    PathBuf::from(format!("runs/{env}/{rule}/seed{seed}"))
}

/// The identity of the run a --resume continues: its config.toml and run.json.
struct Stored {
    out: PathBuf,
    config: Config,
    config_path: PathBuf,
    env: String,
    seed: u64,
    multitask: bool,
    env_options: EnvOptions,
    json_path: PathBuf,
}

impl Stored {
    fn read(args: &TrainArgs) -> Result<Self, CliError> {
        let out = match (&args.out, &args.rule) {
            (Some(out), _) => out.clone(),
            // The default directory of the flags' rule, environment and seed.
            (None, Some(rule)) => {
                let env = match (&args.suite, &args.task, &args.tasks) {
                    (Some(suite), Some(task), _) => format!("{suite}/{task}"),
                    (Some(suite), None, tasks) => {
                        format!("{suite}/{}", tasks.as_deref().unwrap_or("all"))
                    }
                    _ => args.env.clone().unwrap_or_else(|| "pendulum".into()),
                };
                default_out(&env, rule, args.seed.unwrap_or(0))
            }
            (None, None) => {
                return Err(CliError::new(
                    "--resume: name the run with --out DIR (its config.toml and run.json \
                     say the rest)",
                ));
            }
        };
        let config_path = out.join(files::CONFIG);
        let text = std::fs::read_to_string(&config_path).map_err(|e| {
            CliError::new(format!(
                "{}: {} (is {} a run directory?)",
                config_path.display(),
                e.kind(),
                out.display()
            ))
        })?;
        let config = Config::parse(&text, &config_path.display().to_string()).map_err(CliError)?;
        let json_path = out.join(files::RUN_JSON);
        let json: serde_json::Value = std::fs::read_to_string(&json_path)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
            .map_err(|e| CliError::new(format!("{}: {e}", json_path.display())))?;
        let (Some(env), Some(seed)) = (json["env"].as_str(), json["seed"].as_u64()) else {
            return Err(CliError::new(format!(
                "{}: needs the run's `env` (a string) and `seed` (an integer)",
                json_path.display()
            )));
        };
        let env_options = EnvOptions::from_run_json(&json)
            .map_err(|e| CliError::new(format!("{}: {e}", json_path.display())))?;
        Ok(Self {
            out,
            config,
            config_path,
            env: env.to_string(),
            seed,
            multitask: json.get("tasks").is_some(),
            env_options,
            json_path,
        })
    }
}

/// `base` with one layer of the --config file's keys, --offline-data and the --set /
/// KEY=VALUE overrides (one layer, so the checks see them together: an offline protocol in
/// the file may take its data from the flag).
fn with_layer(base: Config, args: &TrainArgs) -> Result<Config, CliError> {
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
    let items: Vec<String> = args.set.iter().chain(&args.overrides).cloned().collect();
    let assigned = config::assignments(&items).map_err(|e| CliError::new(format!("--set {e}")))?;
    if !assigned.is_empty() {
        origin = match &args.config {
            Some(path) => format!("{} and --set", path.display()),
            None => "--set".into(),
        };
    }
    config::merge(&mut layer, assigned);
    flags_agree(&layer, args, &origin)?;
    if let Some(path) = &args.offline_data {
        let train = layer
            .entry("train")
            .or_insert_with(|| toml::Table::new().into());
        if let Some(t) = train.as_table_mut() {
            t.insert("offline_data".into(), path.display().to_string().into());
        }
    }
    if layer.is_empty() {
        return Ok(base);
    }
    let text = toml::to_string(&layer).map_err(|e| CliError::new(e.to_string()))?;
    base.with_overrides(&text, &origin).map_err(|e| {
        // A key of the user's file: say on which of its lines.
        let line = file_text.as_deref().and_then(|file| {
            let rest = e.strip_prefix(&format!("{origin}: "))?;
            let line = config::line_of(file, config::key_in(rest)?)?;
            Some(format!("{origin}: line {line}: {rest}"))
        });
        CliError(line.unwrap_or(e))
    })
}

/// A flag and a key of the layer (`--config`, `--set`) that set the same thing must agree:
/// two settings that disagree are refused, never resolved silently.
fn flags_agree(layer: &toml::Table, args: &TrainArgs, origin: &str) -> Result<(), CliError> {
    let key = |table: &str, name: &str| layer.get(table)?.as_table()?.get(name).cloned();
    let conflict = |flag: String, k: &str, v: toml::Value| {
        Err(CliError::new(format!(
            "{flag}: {origin} sets {k} = {v}; give it once (the flag or the key)"
        )))
    };
    if let (Some(rule), Some(v)) = (&args.rule, key("agent", "rule"))
        && v.as_str() != Some(rule.as_str())
    {
        return conflict(format!("--rule {rule}"), "agent.rule", v);
    }
    if let (Some(steps), Some(v)) = (args.steps, key("train", "total_steps"))
        && v.as_integer() != i64::try_from(steps).ok()
    {
        return conflict(format!("--steps {steps}"), "train.total_steps", v);
    }
    if let (Some(path), Some(v)) = (&args.offline_data, key("train", "offline_data"))
        && v.as_str() != path.to_str()
    {
        return conflict(
            format!("--offline-data {}", path.display()),
            "train.offline_data",
            v,
        );
    }
    for (on, flag, name, want) in [
        (
            args.no_tensorboard,
            "--no-tensorboard",
            "tensorboard",
            false,
        ),
        (args.wandb, "--wandb", "wandb", true),
    ] {
        if let Some(v) = key("log", name).filter(|v| on && v.as_bool() != Some(want)) {
            return conflict(flag.into(), &format!("log.{name}"), v);
        }
    }
    Ok(())
}

/// The environment of the flags (and its task set, for --tasks); a task's own discount
/// goes into `config` where agent.task_discount asks for it.
fn environment(
    args: &TrainArgs,
    config: &mut Config,
) -> Result<(String, Option<TaskSet>), CliError> {
    match (&args.suite, &args.task) {
        (Some(suite), None) => {
            let names = args.tasks.as_deref().unwrap_or("all");
            let tasks = TaskSet::parse(suite, names).map_err(CliError)?;
            if config.agent.task_discount {
                return Err(CliError::new(
                    "agent.task_discount: a multitask run has one γ (agent.gamma) for its tasks",
                ));
            }
            Ok((tasks.env_name(), Some(tasks)))
        }
        (Some(suite), Some(task)) if suite == suites::NATIVE => Err(CliError::new(format!(
            "--suite native --task {task}: one native environment is --env {task}; \
             --suite native takes a set, --tasks NAME,NAME,…"
        ))),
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
            Ok((task.env_name(), None))
        }
        _ => Ok((args.env.clone().unwrap_or_else(|| "pendulum".into()), None)),
    }
}

/// A preset's data path may name the run's suite and task (`data/{suite}/{task}`, as the
/// d4rl and exorl presets do), so one preset serves every task of its suite.
fn expand_data_path(config: &mut Config, args: &TrainArgs) -> Result<(), CliError> {
    let Some(path) = &config.train.offline_data else {
        return Ok(());
    };
    if !path.contains('{') || config.train.protocol == config::Protocol::Online {
        return Ok(());
    }
    let mut expanded = path.clone();
    for (key, value) in [("{suite}", &args.suite), ("{task}", &args.task)] {
        if expanded.contains(key) {
            let value = value.as_deref().ok_or_else(|| {
                CliError::new(format!(
                    "train.offline_data = \"{path}\" names {key}: give --suite and --task, \
                     or --offline-data DIR"
                ))
            })?;
            expanded = expanded.replace(key, value);
        }
    }
    config.train.offline_data = Some(expanded);
    Ok(())
}
