//! `successrl ablate CONFIG.toml`: a grid of tabular experiments (family × rule ×
//! hyper-parameters × seeds) run in parallel, resumable, written as a tidy CSV with one
//! plot per metric.

use crate::error::{CliError, CliResult};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use successrl_tabular::families::{Family, RewardOptions};
use successrl_tabular::lab::{Checkpoint, RunSpec, Sampling, run};
use successrl_tabular::learners::{Approximation, Rule, approx};
use successrl_tabular::memory;
use successrl_tabular::random::random_policy;
use successrl_tabular::targets::hl_gauss::DEFAULT_SIGMA_RATIO;
use successrl_tabular::targets::{BinSupport, CategoricalSupport};
use successrl_tabular::{Mdp, Policy};

/// The experiment file (TOML). Unknown keys are errors.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Names the output folder `figures/<name>/` (unless `--out`).
    pub name: String,
    /// Seeds `0..seeds`: seed `k` draws MDP instance `k` of each family and seeds the
    /// learner.
    #[serde(default = "three")]
    pub seeds: u64,
    /// Defaults for every run (see `RunSpec`).
    #[serde(default)]
    pub run: RunSpec,
    pub families: Vec<FamilyConfig>,
    pub grid: Grid,
}

fn three() -> u64 {
    3
}

/// One MDP family of the grid.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FamilyConfig {
    pub label: String,
    pub gamma: f64,
    pub mdp: Family,
    #[serde(default)]
    pub rewards: RewardOptions,
    /// The evaluated policy: `uniform` or `random` (a seeded random stochastic policy).
    #[serde(default = "uniform")]
    pub policy: String,
}

fn uniform() -> String {
    "uniform".into()
}

/// The swept values; every list left out takes the `run` default.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    pub rule: Vec<String>,
    #[serde(default)]
    pub lr: Vec<f64>,
    #[serde(default)]
    pub sampling: Vec<Sampling>,
    /// Bins/atoms of hl-gauss, c51 and two-hot (default 51).
    #[serde(default)]
    pub bins: Vec<usize>,
    /// HL-Gauss σ / bin width (default 0.75).
    #[serde(default)]
    pub sigma_ratio: Vec<f64>,
    /// β-KL target concentration floor (default 4).
    #[serde(default)]
    pub nu_floor: Vec<f64>,
    /// Value support of the categorical rules (default `[lo, hi]/(1−γ)` of the family).
    pub v_range: Option<[f64; 2]>,
    /// Function approximators (default `run.approximation`).
    #[serde(default)]
    pub approximation: Vec<Approximation>,
}

const RULES: [&str; 7] = [
    "td",
    "psplus",
    "psplus-log",
    "hl-gauss",
    "c51",
    "two-hot",
    "psplus-beta",
];

/// One cell of the grid.
#[derive(Clone, Debug)]
struct Cell {
    family: usize,
    rule: String,
    lr: f64,
    sampling: Sampling,
    bins: usize,
    sigma_ratio: f64,
    nu_floor: f64,
    approximation: Approximation,
    seed: u64,
}

impl Cell {
    /// The hyper-parameters that matter for this rule, as a plot label.
    fn label(&self) -> String {
        let mut l = self.rule.clone();
        match self.rule.as_str() {
            "hl-gauss" => l += &format!(" K={} σ/w={}", self.bins, self.sigma_ratio),
            "c51" | "two-hot" => l += &format!(" K={}", self.bins),
            "psplus-beta" => l += &format!(" ν={}", self.nu_floor),
            _ => {}
        }
        l += &format!(" lr={} {:?}", self.lr, self.sampling).to_lowercase();
        l + " " + &approximation_name(self.approximation)
    }

    fn id(&self, families: &[FamilyConfig]) -> String {
        let raw = format!(
            "{}_{}_seed{}",
            families[self.family].label,
            self.label(),
            self.seed
        );
        raw.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    }
}

/// `tabular`, `linear-d16`, `mlp-d16-h32`: the approximator in labels and the CSV.
fn approximation_name(a: Approximation) -> String {
    match a {
        Approximation::Tabular => "tabular".into(),
        Approximation::Linear { features } => format!("linear-d{features}"),
        Approximation::Mlp { features, hidden } => format!("mlp-d{features}-h{hidden}"),
    }
}

fn list<T: Copy>(values: &[T], default: T) -> Vec<T> {
    if values.is_empty() {
        vec![default]
    } else {
        values.to_vec()
    }
}

/// Checks every value and expands the grid into cells.
fn cells(config: &Config) -> Result<Vec<Cell>, String> {
    let g = &config.grid;
    if config.families.is_empty() {
        return Err("families: the list is empty".into());
    }
    if g.rule.is_empty() {
        return Err("grid.rule: the list is empty".into());
    }
    if let Some(r) = g.rule.iter().find(|r| !RULES.contains(&r.as_str())) {
        return Err(format!(
            "grid.rule: unknown rule '{r}' (expected one of: {})",
            RULES.join(", ")
        ));
    }
    let lrs = list(&g.lr, config.run.lr);
    if let Some(lr) = lrs.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
        return Err(format!(
            "grid.lr (or run.lr): step size {lr} must be positive"
        ));
    }
    if let Some(k) = g.bins.iter().find(|&&k| k < 2) {
        return Err(format!("grid.bins: {k} bins, need at least 2"));
    }
    if let Some(x) = g.sigma_ratio.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
        return Err(format!("grid.sigma_ratio: {x} must be positive"));
    }
    if let Some(x) = g.nu_floor.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
        return Err(format!("grid.nu_floor: {x} must be ≥ 0"));
    }
    let bad_approx = |a: &Approximation| match a {
        Approximation::Tabular => false,
        Approximation::Linear { features } => *features == 0,
        Approximation::Mlp { features, hidden } => *features == 0 || *hidden == 0,
    };
    if let Some(a) = g
        .approximation
        .iter()
        .chain([&config.run.approximation])
        .find(|a| bad_approx(a))
    {
        return Err(format!(
            "approximation {a:?}: features and hidden must be at least 1"
        ));
    }
    if config.run.steps == 0 || config.run.checkpoints == 0 {
        return Err("run.steps and run.checkpoints must be positive".into());
    }
    if config.run.checkpoints > config.run.steps {
        return Err(format!(
            "run.checkpoints = {} exceeds run.steps = {}",
            config.run.checkpoints, config.run.steps
        ));
    }
    if config.run.target_period == 0 {
        return Err("run.target_period must be at least 1 (1: no target copy)".into());
    }
    for (key, x) in [
        ("run.actor_lr", config.run.actor_lr),
        ("run.entropy", config.run.entropy),
    ] {
        if !(x.is_finite() && x >= 0.0) {
            return Err(format!("{key} = {x} must be finite and ≥ 0"));
        }
    }
    let safe = |n: &str| {
        !n.is_empty()
            && n != "."
            && n != ".."
            && n.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    };
    if !safe(&config.name) {
        return Err(format!(
            "name '{}' must be a plain folder name (letters, digits, - _ .)",
            config.name
        ));
    }
    for (i, f) in config.families.iter().enumerate() {
        let at = format!("families '{}'", f.label);
        if config.families[..i].iter().any(|g| g.label == f.label) {
            return Err(format!("{at}: the label is used twice"));
        }
        if !(0.0..1.0).contains(&f.gamma) {
            return Err(format!("{at}: gamma = {} is outside [0, 1)", f.gamma));
        }
        f.mdp.validate().map_err(|e| format!("{at}: {e}"))?;
        f.rewards.validate().map_err(|e| format!("{at}: {e}"))?;
        // Instance 0 stands for the family: reward ranges and value supports are checked
        // before any cell runs.
        let mdp = f
            .mdp
            .generate(f.gamma, f.rewards, 0)
            .map_err(|e| format!("{at}: {e}"))?;
        for &bins in g.bins.iter().chain([&51]) {
            successrl_tabular::memory::check(
                &format!("{at}: grid.bins = {bins}"),
                successrl_tabular::memory::product(&[mdp.states(), mdp.actions(), bins, 8]),
            )?;
        }
        check_critics(config, &at, &mdp)?;
        for rule in ["hl-gauss", "c51"]
            .iter()
            .filter(|r| g.rule.iter().any(|x| x == *r))
        {
            for &bins in &list(&g.bins, 51) {
                let cell = Cell {
                    family: i,
                    rule: rule.to_string(),
                    lr: config.run.lr,
                    sampling: config.run.sampling,
                    bins,
                    sigma_ratio: DEFAULT_SIGMA_RATIO,
                    nu_floor: 0.0,
                    approximation: config.run.approximation,
                    seed: 0,
                };
                make_rule(&cell, &mdp, g.v_range).map_err(|e| format!("{at}: {e}"))?;
            }
        }
    }
    if config.seeds == 0 {
        return Err("seeds: need at least one seed".into());
    }
    if let Some(f) = config
        .families
        .iter()
        .find(|f| f.policy != "uniform" && f.policy != "random")
    {
        return Err(format!(
            "families.policy: '{}' is neither 'uniform' nor 'random'",
            f.policy
        ));
    }
    check_grid(config)?;
    let mut out = Vec::new();
    for family in 0..config.families.len() {
        for rule in &g.rule {
            let base = Cell {
                family,
                rule: rule.clone(),
                lr: config.run.lr,
                sampling: config.run.sampling,
                bins: 0,
                sigma_ratio: 0.0,
                nu_floor: 0.0,
                approximation: config.run.approximation,
                seed: 0,
            };
            let mut cells = expand(
                vec![base],
                &list(&g.approximation, config.run.approximation),
                |c, v| c.approximation = v,
            );
            cells = expand(cells, &lrs, |c, v| c.lr = v);
            cells = expand(cells, &list(&g.sampling, config.run.sampling), |c, v| {
                c.sampling = v
            });
            // Head parameters vary only for the rules that have them.
            if matches!(rule.as_str(), "hl-gauss" | "c51" | "two-hot") {
                cells = expand(cells, &list(&g.bins, 51), |c, v| c.bins = v);
            }
            if rule == "hl-gauss" {
                cells = expand(cells, &list(&g.sigma_ratio, DEFAULT_SIGMA_RATIO), |c, v| {
                    c.sigma_ratio = v
                });
            }
            if rule == "psplus-beta" {
                cells = expand(cells, &list(&g.nu_floor, 4.0), |c, v| c.nu_floor = v);
            }
            let seeds: Vec<u64> = (0..config.seeds).collect();
            out.extend(expand(cells, &seeds, |c, v| c.seed = v));
        }
    }
    Ok(out)
}

/// Every critic the grid builds on `mdp` (family `at`'s instance 0: its sizes are the
/// family's) fits in memory: the approximator's features and parameters, twice with a
/// target copy. `features`, `hidden` and `bins` are user sizes that reach allocations.
fn check_critics(config: &Config, at: &str, mdp: &Mdp) -> Result<(), String> {
    let g = &config.grid;
    let key = match g.approximation.is_empty() {
        true => "run.approximation",
        false => "grid.approximation",
    };
    let copies = if config.run.target_period > 1 { 2 } else { 1 };
    for &approximation in &list(&g.approximation, config.run.approximation) {
        for rule in &g.rule {
            let widths: Vec<(usize, String)> = match rule.as_str() {
                "hl-gauss" | "c51" | "two-hot" => list(&g.bins, 51)
                    .into_iter()
                    .map(|k| (k, format!(", grid.bins = {k}")))
                    .collect(),
                "psplus-beta" => vec![(2, String::new())],
                _ => vec![(1, String::new())],
            };
            for (outputs, bins) in widths {
                let bytes = approx::bytes(approximation, mdp.states(), mdp.actions(), outputs)
                    .and_then(|b| b.checked_mul(copies));
                memory::check(
                    &format!(
                        "{at}: {key} = {} with rule {rule}{bins}",
                        approximation_name(approximation)
                    ),
                    bytes,
                )?;
            }
        }
    }
    Ok(())
}

/// The cells (each with its id) and results.csv (a row per cell and checkpoint) fit in
/// memory: `seeds` and `run.checkpoints` are user sizes, multiplied by the grid's lists.
fn check_grid(config: &Config) -> Result<(), String> {
    let g = &config.grid;
    let len = |n: usize| n.max(1);
    let per_seed = [
        config.families.len(),
        g.rule.len(),
        len(g.approximation.len()),
        len(g.lr.len()),
        len(g.sampling.len()),
        len(g.bins.len()),
        len(g.sigma_ratio.len()),
        len(g.nu_floor.len()),
    ];
    let seeds = usize::try_from(config.seeds).unwrap_or(usize::MAX);
    let mut factors = per_seed.to_vec();
    factors.extend([seeds, std::mem::size_of::<Cell>() + CELL_ID_BYTES]);
    memory::check(
        &format!("seeds = {} (times the grid's lists)", config.seeds),
        memory::product(&factors),
    )?;
    factors.pop();
    // A checkpoint every `steps / checkpoints` steps (as the lab spaces them).
    let (steps, asked) = (config.run.steps, config.run.checkpoints);
    let rows = steps / (steps / asked.max(1)).max(1);
    factors.extend([rows, RESULT_ROW_BYTES]);
    memory::check(
        &format!(
            "run.checkpoints = {} (a results.csv row per cell)",
            config.run.checkpoints
        ),
        memory::product(&factors),
    )
}

/// A cell's id and file name, about.
const CELL_ID_BYTES: usize = 128;
/// A row of results.csv, about (labels, 18 columns).
const RESULT_ROW_BYTES: usize = 160;

/// Every cell of `cells` once per value, with `set` applied.
fn expand<T: Copy>(cells: Vec<Cell>, values: &[T], set: impl Fn(&mut Cell, T)) -> Vec<Cell> {
    cells
        .into_iter()
        .flat_map(|c| {
            values
                .iter()
                .map(|&v| {
                    let mut c = c.clone();
                    set(&mut c, v);
                    c
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

fn make_rule(cell: &Cell, mdp: &Mdp, v_range: Option<[f64; 2]>) -> Result<Rule, String> {
    let r = mdp.range();
    let [lo, hi] = v_range.unwrap_or([r.lo / (1.0 - mdp.gamma()), r.hi / (1.0 - mdp.gamma())]);
    let err = |e: successrl_tabular::targets::hl_gauss::SupportError| {
        format!("grid.v_range/grid.bins/grid.sigma_ratio: {e}")
    };
    Ok(match cell.rule.as_str() {
        "td" => Rule::Td,
        "psplus" => Rule::PsPlus,
        "psplus-log" => Rule::PsPlusLog,
        "hl-gauss" => {
            let support = BinSupport::new(lo, hi, cell.bins).map_err(err)?;
            Rule::HlGauss {
                support,
                sigma: support.sigma(cell.sigma_ratio).map_err(err)?,
            }
        }
        "c51" => Rule::C51 {
            support: CategoricalSupport::new(lo, hi, cell.bins).map_err(err)?,
        },
        "two-hot" => Rule::TwoHot {
            support: CategoricalSupport::new(lo, hi, cell.bins).map_err(err)?,
        },
        _ => Rule::BetaKl {
            nu_floor: cell.nu_floor,
        },
    })
}

const COLUMNS: &str = "family,rule,label,lr,sampling,bins,sigma_ratio,nu_floor,mode,approximation,seed,\
step,value_error,calibration_error,regret,loss,floor_fraction,wall_s";

fn rows(config: &Config, cell: &Cell, checkpoints: &[Checkpoint]) -> String {
    let f = &config.families[cell.family];
    let approx = approximation_name(cell.approximation);
    checkpoints
        .iter()
        .map(|c| {
            format!(
                "{},{},{},{},{:?},{},{},{},{:?},{},{},{},{},{},{},{},{},{}\n",
                f.label,
                cell.rule,
                cell.label(),
                cell.lr,
                cell.sampling,
                cell.bins,
                cell.sigma_ratio,
                cell.nu_floor,
                config.run.mode,
                approx,
                cell.seed,
                c.step,
                c.value_error,
                c.calibration_error,
                c.regret,
                c.loss,
                c.floor_fraction,
                c.wall_s
            )
            .to_lowercase()
        })
        .collect()
}

/// Runs one cell and writes its rows atomically (temporary file, then rename), so a
/// killed run never leaves a half-written cell that resuming would trust.
fn run_cell(config: &Config, cell: &Cell, dir: &Path) -> Result<(), String> {
    let family = &config.families[cell.family];
    let mdp = family
        .mdp
        .generate(family.gamma, family.rewards, cell.seed)
        .map_err(|e| format!("families '{}': {e}", family.label))?;
    let policy = if family.policy == "random" {
        random_policy(
            &mdp,
            &mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(cell.seed),
        )
    } else {
        Policy::uniform(&mdp)
    };
    let rule = make_rule(cell, &mdp, config.grid.v_range)?;
    let spec = RunSpec {
        lr: cell.lr,
        sampling: cell.sampling,
        approximation: cell.approximation,
        ..config.run.clone()
    };
    let checkpoints = run(&mdp, &policy, rule, &spec, cell.seed);
    let id = cell.id(&config.families);
    let tmp = dir.join(format!("{id}.csv.tmp"));
    let done = dir.join(format!("{id}.csv"));
    std::fs::write(&tmp, rows(config, cell, &checkpoints))
        .map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, &done).map_err(|e| format!("{}: {e}", done.display()))
}

/// The experiment file with the `--set KEY=VALUE` assignments over it (dotted keys of the
/// file: `seeds=5`, `run.steps=2000`, `grid.rule=["td","psplus"]`), and the merged TOML.
pub fn load(path: &Path, sets: &[String]) -> Result<(Config, toml::Table), CliError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::new(format!("{name}: cannot read: {e}")))?;
    let file_error =
        |e: &toml::de::Error| CliError::new(successrl_deep::config::toml_error(&name, &text, e));
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| file_error(&e))?;
    if sets.is_empty() {
        let config = toml::from_str(&text).map_err(|e| file_error(&e))?;
        return Ok((config, table));
    }
    let assigned = successrl_deep::config::assignments(sets)
        .map_err(|e| CliError::new(format!("--set {e}")))?;
    successrl_deep::config::merge(&mut table, assigned);
    let config = Config::deserialize(table.clone())
        .map_err(|e| CliError::new(format!("{name} with --set: {}", one_line(&e.to_string()))))?;
    Ok((config, table))
}

fn one_line(message: &str) -> String {
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The grid may grow between calls into one folder (its done cells are kept), but a cell's
/// id does not hold the `run` settings or the families: cells made under others are refused
/// rather than mixed into one results.csv. The merged file is kept as `OUT/ablation.toml`.
fn check_same_setup(out: &Path, table: &toml::Table) -> Result<(), CliError> {
    let path = out.join("ablation.toml");
    let text = toml::to_string(table).map_err(|e| CliError::new(e.to_string()))?;
    if let Ok(before) = std::fs::read_to_string(&path) {
        let before: toml::Table = toml::from_str(&before).map_err(|e| {
            CliError::new(format!("{}: {}", path.display(), one_line(&e.to_string())))
        })?;
        for key in ["run", "families"] {
            if before.get(key) != table.get(key) {
                return Err(CliError::new(format!(
                    "{}: its cells were made with another `{key}` (see {}); choose another \
                     --out, or remove it to start over",
                    out.display(),
                    path.display()
                )));
            }
        }
    }
    std::fs::write(&path, text).map_err(|e| CliError::new(format!("{}: {e}", path.display())))
}

pub fn run_ablation(
    path: &Path,
    sets: &[String],
    out: Option<PathBuf>,
    jobs: Option<usize>,
) -> CliResult {
    let (config, table) = load(path, sets)?;
    if jobs == Some(0) {
        return Err(CliError::new("--jobs must be at least 1"));
    }
    let cells = cells(&config).map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
    let out = out.unwrap_or_else(|| PathBuf::from("figures").join(&config.name));
    let dir = out.join("cells");
    std::fs::create_dir_all(&dir).map_err(|e| CliError::new(format!("{}: {e}", dir.display())))?;
    check_same_setup(&out, &table)?;
    let todo: Vec<&Cell> = cells
        .iter()
        .filter(|c| !dir.join(format!("{}.csv", c.id(&config.families))).exists())
        .collect();
    // More threads than cells would only idle (and a huge --jobs could not be spawned).
    let jobs = jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
        .min(todo.len().max(1));
    eprintln!(
        "{}: {} cells ({} already done), {jobs} threads → {}",
        config.name,
        cells.len(),
        cells.len() - todo.len(),
        out.display()
    );
    let bar = ProgressBar::new(todo.len() as u64).with_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} cells, {elapsed} elapsed, eta {eta} {msg}",
        )
        .expect("valid template"),
    );
    let next = AtomicUsize::new(0);
    let failure = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                while let Some(cell) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                    if let Err(e) = run_cell(&config, cell, &dir) {
                        failure
                            .lock()
                            .expect("no panics while holding the lock")
                            .get_or_insert(e);
                        return;
                    }
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish();
    if let Some(e) = failure.into_inner().expect("threads joined") {
        return Err(CliError::new(e));
    }
    let mut csv = format!("{COLUMNS}\n");
    for cell in &cells {
        let p = dir.join(format!("{}.csv", cell.id(&config.families)));
        csv += &std::fs::read_to_string(&p)
            .map_err(|e| CliError::new(format!("{}: {e}", p.display())))?;
    }
    let results = out.join("results.csv");
    std::fs::write(&results, &csv)
        .map_err(|e| CliError::new(format!("{}: {e}", results.display())))?;
    let figures = crate::plot::ablate::plot_results(&csv, &out).map_err(CliError::new)?;
    eprintln!(
        "wrote {} and {} figures (PNG + SVG)",
        results.display(),
        figures.len()
    );
    Ok(ExitCode::SUCCESS)
}
