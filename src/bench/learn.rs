//! `successrl bench learn`: the project's agent and Stable-Baselines3's SAC trained side
//! by side on the same gymnasium MuJoCo tasks, on this machine, in one command.
//!
//! Both sides write `metrics.csv` in the same units (`step, eval_return, eval_return_std,
//! wall_seconds`: deterministic-actor returns over the same evaluation reset seeds, and
//! the seconds of the whole training loop, simulator, replay, updates and evaluation),
//! so one reader gives the table (return at the last step, mean and 95% t-interval over
//! seeds, environment steps per second) and the learning curves against environment
//! steps and against wall-clock seconds. Every run is resumable: a second call trains
//! only what is missing, then renders.

use crate::error::{CliError, CliResult};
use crate::plot::line::{LinePlot, Series, line_plot};
use crate::report::stats::{Interval, t_interval};
use crate::sweep::local::run_queue;
use crate::sweep::spec::last_metrics_step;
use clap::Args;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use successrl_deep::env::suites;
use successrl_deep::run::files;
use successrl_deep::stop_request;

#[derive(Args)]
pub struct LearnBench {
    /// Gymnasium MuJoCo tasks (v5), comma-separated: names of the d4rl suite
    /// (`halfcheetah`, `hopper`) or `SUITE/TASK` of any suite whose source is gymnasium
    /// (`successrl tasks`).
    #[arg(long, value_delimiter = ',', default_value = "halfcheetah,hopper")]
    tasks: Vec<String>,
    /// Environment steps of every run.
    #[arg(long, default_value_t = 100_000)]
    steps: usize,
    /// Seeds 0 … K−1 of every agent.
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Rules of the project's agent, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "td")]
    rules: Vec<String>,
    /// Configurations of the project's agent, comma-separated: `sb3` (the `sb3` preset:
    /// SB3's plain 256×2 networks and settings), `paper` (the same settings with the
    /// paper's residual LayerNorm networks at small size, 256 wide and 3 deep), and `sb3`
    /// with SB3's update choices: `min` (critics min-ed), `soft` (entropy bootstrapped),
    /// `entropy-1` (entropy target −1 per dimension), `sac` (all three).
    #[arg(long, value_delimiter = ',', default_value = "sb3")]
    configs: Vec<String>,
    /// Peers trained beside ours: `sb3` (Stable-Baselines3's SAC).
    #[arg(long = "with", value_delimiter = ',')]
    with: Vec<String>,
    /// Environment steps between evaluations.
    #[arg(long, default_value_t = 5_000)]
    eval_every: usize,
    /// Deterministic episodes per evaluation.
    #[arg(long, default_value_t = 10)]
    eval_episodes: usize,
    /// Uniform random actions, and no updates, for the first N steps (SB3's
    /// `learning_starts`, the project's `train.random_steps`).
    #[arg(long, default_value_t = 5_000)]
    learning_starts: usize,
    /// Runs at a time. 1 (the default) gives every run the whole machine, which the
    /// speed comparison needs; more share the cores.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// PyTorch threads of each SB3 run (default: the machine's cores divided by --jobs).
    #[arg(long)]
    sb3_threads: Option<usize>,
    /// Python with Stable-Baselines3 (default: the checkout's .venv-sb3, made by `make
    /// bench-sb3-setup` from benches/requirements-sb3.txt).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Where the runs go (one directory per task, agent and seed).
    #[arg(long, default_value = "runs/bench-learn")]
    runs: PathBuf,
    /// Where the table and figures go.
    #[arg(long, default_value = "figures/bench-learn")]
    out: PathBuf,
    /// Render the table and figures from the runs there are; train nothing.
    #[arg(long)]
    report_only: bool,
}

/// The checkout this binary was built from (benches/, .venv-sb3).
const TREE: &str = concat!(env!("CARGO_MANIFEST_DIR"));

/// What differs between the two sides beyond what the command sets for both, written
/// under the table (the `sb3` preset's header says the same).
const DIFFERENCES: &str = "Same on both sides: the gymnasium task and simulator \
versions, plain MLPs of 256×2 (ReLU, `nn.Linear` initialisation) for the actor and each \
of 2 critics (the `sb3` configuration), batch 256, Adam at 3e-4, γ 0.99, τ 0.005, replay \
as large as the run, the first learning-starts steps uniform random with no update, then \
one gradient step per environment step, the entropy coefficient starting at 1, \
deterministic evaluation every eval-every steps over the same reset seeds, wall seconds \
of the whole loop (simulator, replay, updates, evaluation). Different (the paper's agent, \
Appendix A.2, against SB3's SAC; the `min`, `soft`, `entropy-1` and `sac` configurations \
remove the first three): the critics' next-state values are averaged, not \
min-ed, in the target and in the actor's objective; the entropy is not bootstrapped into \
the target; the entropy target is −0.5 per action dimension (SB3: −1); log σ is squashed \
into [−5, 2] by tanh (SB3 clamps to [−20, 2]); the temperature's loss is α·(H − H̄) (SB3: \
−log α·(log π + H̄)); rewards outside the task's estimated bounds are clipped and \
counted (column clipped rewards: all seeds' training rewards, from metrics.csv; SB3 clips \
none); ours is one Rust process with the simulator in a child process (the bridge), SB3 \
one Python process with the simulator in it.";

/// Who trains a run.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Side {
    /// The project's agent: a configuration of [`configuration`] and a rule.
    Ours {
        config: String,
        rule: String,
    },
    Sb3,
}

impl Side {
    fn label(&self) -> String {
        match self {
            Side::Ours { config, rule } => format!("successrl {rule} ({config} config)"),
            Side::Sb3 => "SB3 SAC".into(),
        }
    }

    fn dir_name(&self) -> String {
        match self {
            Side::Ours { config, rule } => format!("{rule}-{config}"),
            Side::Sb3 => "sb3-sac".into(),
        }
    }
}

struct LearnRun {
    task: suites::Task,
    side: Side,
    seed: u64,
    dir: PathBuf,
}

/// The configurations of the project's agent: name, `train`'s settings beyond the `sb3`
/// preset (which holds SB3's), and what they change (written under the table). Beside the
/// paper's networks, each of SB3's three update differences can be removed alone, or all
/// of them at once (`sac`), to find which one a gap in return comes from.
const CONFIGURATIONS: &[(&str, &[&str], &str)] = &[
    ("sb3", &[], "the `sb3` preset"),
    (
        "paper",
        &[
            "agent.actor.layout=\"residual\"",
            "agent.actor.depth=3",
            "agent.critic.layout=\"residual\"",
            "agent.critic.depth=3",
        ],
        "the paper's residual LayerNorm networks at 256×3",
    ),
    (
        "min",
        &["agent.critic_aggregation=\"min\""],
        "the critics min-ed (target and actor), as SB3",
    ),
    (
        "soft",
        &["agent.bootstrap_entropy=true"],
        "the entropy bootstrapped into the target, as SB3",
    ),
    (
        "entropy-1",
        &["agent.target_entropy_per_dim=-1.0"],
        "the entropy target −1 per action dimension, as SB3",
    ),
    (
        "sac",
        &[
            "agent.critic_aggregation=\"min\"",
            "agent.bootstrap_entropy=true",
            "agent.target_entropy_per_dim=-1.0",
        ],
        "all three of SB3's update choices (min, soft target, entropy target −1)",
    ),
];

/// `train`'s settings of a configuration beyond the `sb3` preset.
fn configuration(name: &str) -> Result<&'static [&'static str], String> {
    CONFIGURATIONS
        .iter()
        .find(|(n, ..)| *n == name)
        .map(|(_, extra, _)| *extra)
        .ok_or_else(|| {
            let known: Vec<&str> = CONFIGURATIONS.iter().map(|(n, ..)| *n).collect();
            format!(
                "--configs {name}: unknown configuration (known: {})",
                known.join(", ")
            )
        })
}

pub fn run(args: &LearnBench) -> CliResult {
    let runs = plan(args).map_err(CliError)?;
    if !args.report_only {
        let code = train(args, &runs)?;
        if code != ExitCode::SUCCESS {
            return Ok(code);
        }
    }
    report(args, &runs).map_err(CliError)?;
    Ok(ExitCode::SUCCESS)
}

/// Every run of the command, seed-major (so a partial benchmark holds whole seeds).
fn plan(args: &LearnBench) -> Result<Vec<LearnRun>, String> {
    if args.steps == 0 || args.eval_every == 0 || args.seeds == 0 || args.jobs == 0 {
        return Err("--steps, --eval-every, --seeds and --jobs must be at least 1".into());
    }
    for peer in &args.with {
        if peer != "sb3" {
            return Err(format!("--with {peer}: unknown peer (known: sb3)"));
        }
    }
    let mut sides = vec![];
    for config in &args.configs {
        configuration(config)?;
        for rule in &args.rules {
            if !successrl_deep::agent::RULES.contains(&rule.as_str()) {
                return Err(format!(
                    "--rules {rule}: unknown rule ({})",
                    successrl_deep::agent::RULES.join(", ")
                ));
            }
            sides.push(Side::Ours {
                config: config.clone(),
                rule: rule.clone(),
            });
        }
    }
    if !args.with.is_empty() {
        sides.push(Side::Sb3);
    }
    let mut tasks = vec![];
    for name in &args.tasks {
        let (suite, task) = name.split_once('/').unwrap_or(("d4rl", name));
        let task = suites::find(suite, task).map_err(|e| format!("--tasks {name}: {e}"))?;
        if task.source != "gymnasium" {
            return Err(format!(
                "--tasks {name}: {} is not a gymnasium task (bench learn compares on \
                 gymnasium's MuJoCo tasks)",
                task.id
            ));
        }
        tasks.push(task);
    }
    let mut runs = vec![];
    for seed in 0..args.seeds {
        for task in &tasks {
            for side in &sides {
                runs.push(LearnRun {
                    task: task.clone(),
                    side: side.clone(),
                    seed,
                    dir: args
                        .runs
                        .join(&task.name)
                        .join(side.dir_name())
                        .join(format!("seed{seed}")),
                });
            }
        }
    }
    Ok(runs)
}

/// Trains (or resumes) the runs that have not reached `--steps`, `--jobs` at a time.
fn train(args: &LearnBench, runs: &[LearnRun]) -> Result<ExitCode, CliError> {
    let exe = std::env::current_exe().map_err(|e| CliError::new(format!("successrl: {e}")))?;
    let python = args
        .python
        .clone()
        .unwrap_or_else(|| Path::new(TREE).join(".venv-sb3/bin/python"));
    let script = sb3_script();
    if runs.iter().any(|r| r.side == Side::Sb3) {
        script.as_ref().map_err(CliError::new)?;
        check_versions(&python).map_err(CliError)?;
    }
    let script = script.unwrap_or_default();
    stop_request::install().map_err(CliError)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = args.sb3_threads.unwrap_or((cores / args.jobs).max(1));
    let todo: Vec<&LearnRun> = runs
        .iter()
        .filter(|r| last_metrics_step(&r.dir.join(files::METRICS_CSV)) != Some(args.steps))
        .collect();
    println!(
        "{} runs: {} finished, {} to train, {} at a time",
        runs.len(),
        runs.len() - todo.len(),
        todo.len(),
        args.jobs
    );
    let end = run_queue(
        &todo,
        args.jobs,
        |run| format!("{} {} seed {}", run.task.name, run.side.label(), run.seed),
        |run| {
            let cmd = match &run.side {
                Side::Sb3 => sb3_command(&python, &script, args, run, threads),
                Side::Ours { config, rule } => ours_command(&exe, args, run, config, rule),
            };
            (cmd, run.dir.clone())
        },
    );
    if let Some(sig) = end.stopped {
        eprintln!(
            "stopped by {}: the same command again resumes the runs",
            stop_request::name(sig)
        );
        return Ok(ExitCode::from(stop_request::exit_code(sig)));
    }
    if end.failed > 0 {
        eprintln!(
            "error: {} runs failed; each run's train.log has its output, and the same \
             command again retries them",
            end.failed
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `successrl train` for one of our runs: the `sb3` preset, the configuration's settings,
/// the command's steps and evaluation schedule; `--resume` where a checkpoint exists.
fn ours_command(
    exe: &Path,
    args: &LearnBench,
    run: &LearnRun,
    config: &str,
    rule: &str,
) -> Command {
    let mut cmd = Command::new(exe);
    cmd.arg("train");
    if successrl_deep::checkpoint::latest(&run.dir).is_some() {
        cmd.args(["--resume", "--steps", &args.steps.to_string()]);
    } else {
        let sets = [
            format!("train.eval_every={}", args.eval_every),
            format!("train.checkpoint_every={}", args.eval_every),
            format!("train.eval_episodes={}", args.eval_episodes),
            format!("train.random_steps={}", args.learning_starts),
            format!("train.replay_capacity={}", args.steps.max(1)),
        ];
        cmd.args(["--suite", "d4rl", "--task", &run.task.name, "--rule", rule])
            .args(["--preset", "sb3", "--seed", &run.seed.to_string()])
            .args(["--steps", &args.steps.to_string(), "--no-tensorboard"]);
        let extra = configuration(config).expect("checked in plan");
        for set in sets.iter().map(String::as_str).chain(extra.iter().copied()) {
            cmd.args(["--set", set]);
        }
    }
    cmd.arg("--out").arg(&run.dir);
    cmd
}

/// `benches/learn_sb3.py` of the source tree this binary was built from, or of the
/// working directory (a copy of the tree elsewhere).
fn sb3_script() -> Result<PathBuf, String> {
    let script = "benches/learn_sb3.py";
    [Path::new(TREE).join(script), PathBuf::from(script)]
        .into_iter()
        .find(|p| p.is_file())
        .ok_or_else(|| {
            format!("{script} is neither in {TREE} nor in the working directory (bench learn runs the source tree's script)")
        })
}

/// `benches/learn_sb3.py` for one SB3 run, with the settings ours use.
fn sb3_command(
    python: &Path,
    script: &Path,
    args: &LearnBench,
    run: &LearnRun,
    threads: usize,
) -> Command {
    let mut cmd = Command::new(python);
    cmd.arg(script)
        .args(["--env", &run.task.id])
        .args(["--episode-steps", &run.task.episode_steps.to_string()])
        .args(["--seed", &run.seed.to_string()])
        .args(["--steps", &args.steps.to_string()])
        .args(["--eval-every", &args.eval_every.to_string()])
        .args(["--eval-episodes", &args.eval_episodes.to_string()])
        .args(["--learning-starts", &args.learning_starts.to_string()])
        .args(["--buffer-size", &args.steps.max(1).to_string()])
        .args(["--threads", &threads.to_string()])
        .arg("--out")
        .arg(&run.dir)
        .env("MUJOCO_GL", "disable")
        .env("PYTHONUNBUFFERED", "1");
    cmd
}

/// The simulator versions of the bridge's Python and of SB3's must agree (both sides
/// step the same gymnasium and MuJoCo).
fn check_versions(sb3_python: &Path) -> Result<(), String> {
    let probe = "import gymnasium, mujoco; print(gymnasium.__version__, mujoco.__version__)";
    let ask = |python: &Path| -> Result<String, String> {
        let out = Command::new(python)
            .args(["-c", probe])
            .output()
            .map_err(|e| format!("{}: {e}", python.display()))?;
        if !out.status.success() {
            return Err(format!(
                "{}: cannot import gymnasium and mujoco ({}); `make bench-sb3-setup` makes \
                 .venv-sb3",
                python.display(),
                String::from_utf8_lossy(&out.stderr)
                    .trim()
                    .lines()
                    .last()
                    .unwrap_or("")
            ));
        }
        Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    let bridge = successrl_deep::env::bridge::BridgeOptions::from_env()?;
    let (ours, theirs) = (ask(&bridge.python)?, ask(sb3_python)?);
    if ours != theirs {
        return Err(format!(
            "the simulators differ: gymnasium and mujoco {ours} in {} but {theirs} in {}",
            bridge.python.display(),
            sb3_python.display()
        ));
    }
    Ok(())
}

/// One run's evaluations: (step, return, cumulative wall seconds).
struct Curve {
    points: Vec<(f64, f64, f64)>,
    /// Training rewards clipped into the task's range (ours; SB3 clips none).
    clipped: u64,
}

impl Curve {
    /// Environment steps per second over the whole run.
    fn rate(&self) -> f64 {
        let last = self.points.last().expect("a finished curve");
        last.0 / last.2
    }

    /// Environment steps per second from the first evaluation at or after `starts` (when
    /// every step also updates) to the last: the rate of the learning loop alone.
    fn learning_rate(&self, starts: usize) -> f64 {
        let last = self.points.last().expect("a finished curve");
        match self.points.iter().find(|p| p.0 as usize >= starts) {
            Some(first) if first.0 < last.0 => (last.0 - first.0) / (last.2 - first.2),
            _ => f64::NAN,
        }
    }
}

/// `metrics.csv` of either side. `wall_seconds` restarts at 0 in a resumed process; the
/// seconds before it are those of the last row the killed process wrote (what it did
/// after that row is retrained, and not counted twice).
fn read_curve(dir: &Path) -> Result<Option<Curve>, String> {
    let path = dir.join(files::METRICS_CSV);
    if !path.exists() {
        return Ok(None);
    }
    let at = path.display();
    let mut reader = csv::Reader::from_path(&path).map_err(|e| format!("{at}: {e}"))?;
    let headers = reader.headers().map_err(|e| format!("{at}: {e}"))?.clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("{at}: no column {name}"))
    };
    let (step, ret, wall) = (
        column("step")?,
        column("eval_return")?,
        column("wall_seconds")?,
    );
    let clipped_column = headers.iter().position(|h| h == "clipped_rewards");
    let (mut points, mut offset, mut last_wall, mut clipped) = (vec![], 0.0, 0.0, 0);
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| format!("{at}: row {}: {e}", i + 1))?;
        let number = |c: usize| -> Result<f64, String> {
            record.get(c).and_then(|v| v.parse().ok()).ok_or_else(|| {
                format!(
                    "{at}: row {}: column {} is not a number",
                    i + 1,
                    &headers[c]
                )
            })
        };
        if let Some(c) = clipped_column {
            clipped = number(c)? as u64;
        }
        let w = number(wall)?;
        if w < last_wall {
            offset += last_wall;
        }
        last_wall = w;
        points.push((number(step)?, number(ret)?, offset + w));
    }
    Ok(Some(Curve { points, clipped }))
}

/// One agent on one task: its seeds' curves.
struct Group<'a> {
    side: &'a Side,
    curves: Vec<(u64, Curve)>,
}

/// The table (`table.csv`, `table.md`), the curves (`curves.csv`) and two figures per
/// task (`TASK-steps`, `TASK-wall`, PNG and SVG), from the runs that reached `--steps`.
fn report(args: &LearnBench, runs: &[LearnRun]) -> Result<(), String> {
    let mut by_task: BTreeMap<&str, Vec<Group>> = BTreeMap::new();
    let mut missing = 0;
    for run in runs {
        let curve = match read_curve(&run.dir)? {
            Some(c) if c.points.last().is_some_and(|p| p.0 as usize == args.steps) => c,
            _ => {
                missing += 1;
                continue;
            }
        };
        let groups = by_task.entry(&run.task.name).or_default();
        match groups.iter_mut().find(|g| *g.side == run.side) {
            Some(g) => g.curves.push((run.seed, curve)),
            None => groups.push(Group {
                side: &run.side,
                curves: vec![(run.seed, curve)],
            }),
        }
    }
    if by_task.is_empty() {
        return Err(format!(
            "{}: no run has reached step {} yet",
            args.runs.display(),
            args.steps
        ));
    }
    fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut csv = String::from(
        "task,agent,seeds,steps,return_mean,return_ci_lo,return_ci_hi,vs_sb3_ci,steps_per_second,\
         learning_steps_per_second,speed_vs_sb3,clipped_rewards,returns\n",
    );
    let mut md = format!(
        "| task | agent | seeds | return at {} steps, mean [95% CI] | mean vs SB3's CI | env \
         steps/s, whole run | env steps/s, learning | vs SB3 (learning) | clipped rewards |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        args.steps
    );
    let mut curves_csv = String::from("task,agent,seed,step,eval_return,wall_seconds\n");
    let median = |xs: Vec<f64>| crate::report::stats::percentile(&xs, 50.0);
    for (task, groups) in &by_task {
        let learning = |g: &Group| {
            median(
                g.curves
                    .iter()
                    .map(|(_, c)| c.learning_rate(args.learning_starts))
                    .collect(),
            )
        };
        let finals = |g: &Group| -> Vec<f64> {
            g.curves
                .iter()
                .map(|(_, c)| c.points.last().expect("finished").1)
                .collect()
        };
        let sb3 = groups.iter().find(|g| *g.side == Side::Sb3);
        let sb3_rate = sb3.map(&learning);
        // The learning goal: our mean inside SB3's 95% interval over seeds, or above it.
        let sb3_ci = sb3.map(|g| t_interval(&finals(g)));
        let (mut by_steps, mut by_wall) = (vec![], vec![]);
        for g in groups {
            let finals = finals(g);
            let i = t_interval(&finals);
            let verdict = match sb3_ci {
                Some(_) if *g.side == Side::Sb3 => "–",
                Some(c) if i.mean > c.hi => "above",
                Some(c) if i.mean >= c.lo => "within",
                Some(_) => "below",
                None => "–",
            };
            let whole = median(g.curves.iter().map(|(_, c)| c.rate()).collect());
            let r = learning(g);
            let speed = sb3_rate.map_or(f64::NAN, |s| r / s);
            let clipped: u64 = g.curves.iter().map(|(_, c)| c.clipped).sum();
            let label = g.side.label();
            let _ = writeln!(
                csv,
                "{task},{label},{},{},{},{},{},{verdict},{whole:.2},{r:.2},{speed:.3},{clipped},{}",
                finals.len(),
                args.steps,
                i.mean,
                i.lo,
                i.hi,
                finals
                    .iter()
                    .map(|v| format!("{v:.1}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            let _ = writeln!(
                md,
                "| {task} | {label} | {} | {:.0} [{:.0}, {:.0}] | {verdict} | {whole:.1} | {r:.1} | {} | {clipped} |",
                finals.len(),
                i.mean,
                i.lo,
                i.hi,
                if speed.is_finite() {
                    format!("{speed:.2}×")
                } else {
                    "–".into()
                }
            );
            for (seed, c) in &g.curves {
                for &(s, v, w) in &c.points {
                    let _ = writeln!(curves_csv, "{task},{label},{seed},{s},{v},{w:.3}");
                }
            }
            by_steps.push(series(&label, g, |p| p.0));
            by_wall.push(series(&label, g, |p| p.2));
        }
        for (suffix, x_label, series) in [
            ("steps", "environment steps", &by_steps),
            ("wall", "wall-clock seconds (whole training loop)", &by_wall),
        ] {
            let title = format!("{task}: evaluation return (mean, 95% CI over seeds)");
            line_plot(
                &args.out.join(format!("{task}-{suffix}")),
                &LinePlot {
                    title: &title,
                    x_label,
                    y_label: "return (deterministic actor)",
                    log_x: false,
                    log_y: false,
                    series,
                    shade_x: None,
                },
            )?;
        }
    }
    let configs: Vec<String> = CONFIGURATIONS
        .iter()
        .filter(|(n, ..)| args.configs.iter().any(|c| c == n))
        .map(|(n, _, what)| format!("`{n}`: {what}"))
        .collect();
    let _ = write!(
        md,
        "\nSpeeds are medians over seeds; \"learning\" counts from the first evaluation at or \
         after step {} (every step then also updates) to the last. {}\n\nConfigurations \
         of successrl's agent: {}.\n\n{DIFFERENCES}\n",
        args.learning_starts,
        about(runs),
        configs.join("; ")
    );
    for (name, text) in [
        ("table.csv", &csv),
        ("table.md", &md),
        ("curves.csv", &curves_csv),
    ] {
        let path = args.out.join(name);
        fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    print!("{md}");
    if missing > 0 {
        println!(
            "({missing} of {} runs have not reached step {} and are left out)",
            runs.len(),
            args.steps
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// The machine this report is rendered on (the runs' own record is their `run.json` and
/// `sb3.json`), and the PyTorch threads the SB3 runs of the table trained with.
fn about(runs: &[LearnRun]) -> String {
    let cpu = fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads: std::collections::BTreeSet<u64> = runs
        .iter()
        .filter(|r| r.side == Side::Sb3)
        .filter_map(|r| fs::read_to_string(r.dir.join("sb3.json")).ok())
        .filter_map(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .filter_map(|v| v["versions"]["torch_threads"].as_u64())
        .collect();
    let threads = match threads.len() {
        0 => String::new(),
        _ => format!(
            " SB3 trained with {} PyTorch thread(s) per run.",
            threads
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(" or ")
        ),
    };
    format!(
        "Rendered on: {cpu}, {cores} cores ({}).{threads}",
        successrl_deep::platform::simd_class()
    )
}

/// A group's mean curve with its 95% t-band, against `x` of each evaluation (the step,
/// or the wall seconds averaged over seeds at that step).
fn series(label: &str, g: &Group, x: impl Fn(&(f64, f64, f64)) -> f64) -> Series {
    let mut at: BTreeMap<u64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for (_, c) in &g.curves {
        for p in &c.points {
            let e = at.entry(p.0 as u64).or_default();
            e.0.push(p.1);
            e.1.push(x(p));
        }
    }
    let (mut points, mut band) = (vec![], vec![]);
    for (returns, xs) in at.values() {
        let Interval { mean, lo, hi } = t_interval(returns);
        let x = xs.iter().sum::<f64>() / xs.len() as f64;
        points.push((x, mean));
        band.push((x, lo, hi));
    }
    Series {
        label: label.to_string(),
        points,
        band: Some(band),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{TrainArgs, compose};
    use clap::Parser;
    use successrl_deep::config::Config;
    use successrl_deep::nets::MlpShape;

    fn args(configs: &str) -> LearnBench {
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            bench: LearnBench,
        }
        Cli::parse_from([
            "bench",
            "--tasks",
            "hopper",
            "--configs",
            configs,
            "--steps",
            "20000",
        ])
        .bench
    }

    /// The config `train` composes from the command of configuration `config`'s first
    /// TD run in `runs` (as `successrl train` would parse it).
    fn composed(a: &LearnBench, runs: &[LearnRun], config: &str) -> Config {
        let side = Side::Ours {
            config: config.into(),
            rule: "td".into(),
        };
        let run = runs.iter().find(|r| r.side == side).unwrap();
        let cmd = ours_command(Path::new("successrl"), a, run, config, "td");
        let words = cmd.get_args().map(|s| s.to_string_lossy().into_owned());
        let parsed =
            TrainArgs::try_parse_from(std::iter::once("train".to_string()).chain(words.skip(1)))
                .unwrap();
        compose(&parsed).map_err(|e| e.0).unwrap().config
    }

    /// What each configuration trains: `sb3` is the preset (SB3's 256×2 plain networks),
    /// `paper` the paper's residual networks at 256×3; both keep the command's steps,
    /// evaluation schedule, learning starts and a replay as long as the run.
    #[test]
    fn configurations_compose_into_the_intended_configs() {
        let a = args("sb3,paper");
        let runs = plan(&a).unwrap();
        assert_eq!(runs.len(), 3 * 2, "3 seeds × 2 configurations");
        for (config, actor, critic) in [
            ("sb3", MlpShape::plain(256, 2), MlpShape::plain(256, 2)),
            (
                "paper",
                MlpShape::residual(256, 3),
                MlpShape::residual(256, 3),
            ),
        ] {
            let c = composed(&a, &runs, config);
            assert_eq!((c.agent.actor, c.agent.critic), (actor, critic), "{config}");
            assert_eq!(c.agent.rule, "td");
            let t = &c.train;
            assert_eq!(
                (
                    t.total_steps,
                    t.eval_every,
                    t.random_steps,
                    t.replay_capacity
                ),
                (20000, 5000, 5000, 20000),
                "{config}"
            );
            assert_eq!(
                (c.agent.batch_size, c.agent.critics, c.agent.n_step),
                (256, 2, 1)
            );
        }
    }

    /// The update ablations are the `sb3` preset with exactly SB3's choice(s) switched on.
    #[test]
    fn update_ablations_switch_on_sb3_choices() {
        use successrl_deep::config::Aggregation::{Mean, Min};
        let a = args("sb3,min,soft,entropy-1,sac");
        let runs = plan(&a).unwrap();
        for (config, want) in [
            ("sb3", (Mean, false, -0.5)),
            ("min", (Min, false, -0.5)),
            ("soft", (Mean, true, -0.5)),
            ("entropy-1", (Mean, false, -1.0)),
            ("sac", (Min, true, -1.0)),
        ] {
            let g = composed(&a, &runs, config).agent;
            assert_eq!(
                (
                    g.critic_aggregation,
                    g.bootstrap_entropy,
                    g.target_entropy_per_dim
                ),
                want,
                "{config}"
            );
            assert_eq!(g.actor, MlpShape::plain(256, 2), "{config}");
        }
        assert!(plan(&args("sb3,max")).is_err());
    }
}
