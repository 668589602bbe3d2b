//! `successrl targets RULE --input IN.csv`: the shared target rules on a CSV of
//! transitions (one row per transition; `terminal` is 0/1 for the next state).

use crate::error::{CliError, CliResult};
use clap::Args;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_tabular::RewardRange;
use successrl_tabular::targets::hl_gauss::DEFAULT_SIGMA_RATIO;
use successrl_tabular::targets::{
    BetaMoments, BinSupport, CategoricalSupport, beta_target, c51_project, hl_gauss_project,
    psplus_target, td_target, two_hot,
};

const RULES: &str = "td, psplus, hl-gauss, c51, two-hot, beta";

#[derive(Args)]
pub struct TargetsArgs {
    /// Target rule.
    #[arg(value_parser = ["td", "psplus", "hl-gauss", "c51", "two-hot", "beta"])]
    rule: String,
    /// Input CSV with a header row (columns depend on the rule; the book, "The tabular laboratory").
    #[arg(long)]
    input: PathBuf,
    /// Output CSV (default: standard output).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Discount γ ∈ [0, 1).
    #[arg(long)]
    gamma: Option<f64>,
    /// Reward range LO,HI = −R₋,R₊ (psplus, beta).
    #[arg(long, allow_hyphen_values = true)]
    reward_range: Option<String>,
    /// Number of bins (hl-gauss) or atoms (c51), at least 2.
    #[arg(long)]
    bins: Option<usize>,
    /// Value support LO,HI (hl-gauss, c51).
    #[arg(long, allow_hyphen_values = true)]
    v_range: Option<String>,
    /// HL-Gauss σ as a multiple of the bin width.
    #[arg(long)]
    sigma_ratio: Option<f64>,
    /// Floor ν_floor on the projected Beta concentration (beta).
    #[arg(long)]
    nu_floor: Option<f64>,
}

/// A rule with its validated parameters.
enum Rule {
    Td,
    PsPlus(RewardRange),
    HlGauss(BinSupport, f64),
    C51(CategoricalSupport),
    TwoHot(CategoricalSupport),
    Beta(RewardRange, f64),
}

impl Rule {
    /// Input columns after `reward,terminal`.
    fn inputs(&self) -> Vec<String> {
        match self {
            Rule::Td | Rule::PsPlus(_) | Rule::HlGauss(..) | Rule::TwoHot(_) => vec!["next".into()],
            Rule::C51(s) => (0..s.atoms).map(|i| format!("p{i}")).collect(),
            Rule::Beta(..) => vec!["alpha".into(), "beta".into()],
        }
    }
    fn outputs(&self) -> Vec<String> {
        match self {
            Rule::Td | Rule::PsPlus(_) => vec!["target".into()],
            Rule::HlGauss(s, _) => (0..s.bins).map(|i| format!("p{i}")).collect(),
            Rule::C51(s) | Rule::TwoHot(s) => (0..s.atoms).map(|i| format!("p{i}")).collect(),
            Rule::Beta(..) => ["mean", "var", "nu", "alpha", "beta"]
                .map(String::from)
                .to_vec(),
        }
    }
}

/// A support error in terms of this command's flags.
fn support_error(e: successrl_tabular::targets::hl_gauss::SupportError) -> CliError {
    CliError::new(format!("--v-range/--bins/--sigma-ratio: {e}"))
}

/// Parses `LO,HI` given to `flag`.
pub fn pair(flag: &str, text: &str) -> Result<(f64, f64), CliError> {
    let parsed = text
        .split_once(',')
        .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)));
    parsed.ok_or_else(|| CliError::new(format!("{flag} '{text}' is not of the form LO,HI")))
}

fn required<T: Clone>(rule: &str, flag: &str, value: &Option<T>) -> Result<T, CliError> {
    value
        .clone()
        .ok_or_else(|| CliError::new(format!("rule {rule} needs {flag}")))
}

/// Validates the flags of `args` for its rule; flags the rule does not use are errors.
fn rule_from(args: &TargetsArgs) -> Result<(Rule, f64), CliError> {
    let name = args.rule.as_str();
    let gamma = required(name, "--gamma", &args.gamma)?;
    if !(0.0..1.0).contains(&gamma) {
        return Err(CliError::new(format!("--gamma {gamma} is outside [0, 1)")));
    }
    let range = || -> Result<RewardRange, CliError> {
        let (lo, hi) = pair(
            "--reward-range",
            &required(name, "--reward-range", &args.reward_range)?,
        )?;
        RewardRange::new(lo, hi).map_err(|e| CliError::new(format!("--reward-range: {e}")))
    };
    let support = || -> Result<(f64, f64, usize), CliError> {
        let (lo, hi) = pair("--v-range", &required(name, "--v-range", &args.v_range)?)?;
        let bins = required(name, "--bins", &args.bins)?;
        // Each row holds a few vectors of `bins` f64 (edges, CDFs, probabilities).
        successrl_tabular::memory::check(
            &format!("--bins {bins}"),
            successrl_tabular::memory::product(&[bins, 8, 4]),
        )
        .map_err(CliError)?;
        Ok((lo, hi, bins))
    };
    let (rule, used): (Rule, &[&str]) = match name {
        "td" => (Rule::Td, &[]),
        "psplus" => (Rule::PsPlus(range()?), &["--reward-range"]),
        "hl-gauss" => {
            let (lo, hi, k) = support()?;
            let s = BinSupport::new(lo, hi, k).map_err(support_error)?;
            let sigma = s
                .sigma(args.sigma_ratio.unwrap_or(DEFAULT_SIGMA_RATIO))
                .map_err(support_error)?;
            (
                Rule::HlGauss(s, sigma),
                &["--v-range", "--bins", "--sigma-ratio"],
            )
        }
        "c51" => {
            let (lo, hi, k) = support()?;
            let s = CategoricalSupport::new(lo, hi, k).map_err(support_error)?;
            (Rule::C51(s), &["--v-range", "--bins"])
        }
        "two-hot" => {
            let (lo, hi, k) = support()?;
            let s = CategoricalSupport::new(lo, hi, k).map_err(support_error)?;
            (Rule::TwoHot(s), &["--v-range", "--bins"])
        }
        "beta" => {
            let floor = required(name, "--nu-floor", &args.nu_floor)?;
            if !(floor.is_finite() && floor >= 0.0) {
                return Err(CliError::new(format!(
                    "--nu-floor {floor} must be a finite number ≥ 0"
                )));
            }
            (
                Rule::Beta(range()?, floor),
                &["--reward-range", "--nu-floor"],
            )
        }
        other => {
            return Err(CliError::new(format!(
                "unknown rule '{other}' (expected one of: {RULES})"
            )));
        }
    };
    let given = [
        ("--reward-range", args.reward_range.is_some()),
        ("--bins", args.bins.is_some()),
        ("--v-range", args.v_range.is_some()),
        ("--sigma-ratio", args.sigma_ratio.is_some()),
        ("--nu-floor", args.nu_floor.is_some()),
    ];
    if let Some((flag, _)) = given
        .iter()
        .find(|(flag, set)| *set && !used.contains(flag))
    {
        return Err(CliError::new(format!(
            "{flag} does not apply to rule {name}"
        )));
    }
    Ok((rule, gamma))
}

/// One parsed input row: reward, terminal flag and the rule's next-state columns.
struct Row {
    line: u64,
    reward: f64,
    terminal: bool,
    next: Vec<f64>,
}

fn read_rows(path: &Path, columns: &[String]) -> Result<Vec<Row>, CliError> {
    let file = path.display();
    let mut reader = csv::Reader::from_path(path)
        .map_err(|e| CliError::new(format!("{file}: cannot read: {e}")))?;
    let header = reader
        .headers()
        .map_err(|e| CliError::new(format!("{file}: {e}")))?
        .clone();
    let find = |name: &str| -> Result<usize, CliError> {
        header.iter().position(|h| h.trim() == name).ok_or_else(|| {
            CliError::new(format!(
                "{file}: missing column '{name}' (header: {})",
                header.iter().collect::<Vec<_>>().join(",")
            ))
        })
    };
    let reward_col = find("reward")?;
    let terminal_col = find("terminal")?;
    let next_cols = columns
        .iter()
        .map(|c| find(c))
        .collect::<Result<Vec<_>, _>>()?;
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| CliError::new(format!("{file}: {e}")))?;
        let line = record.position().map_or(0, csv::Position::line);
        let number = |col: usize| -> Result<f64, CliError> {
            let text = record.get(col).unwrap_or("").trim();
            text.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    CliError::new(format!(
                        "{file}: line {line}, column '{}': '{text}' is not a finite number",
                        &header[col]
                    ))
                })
        };
        let terminal = match record.get(terminal_col).map(str::trim) {
            Some("0") => false,
            Some("1") => true,
            other => {
                return Err(CliError::new(format!(
                    "{file}: line {line}, column 'terminal': expected 0 or 1, got '{}'",
                    other.unwrap_or("")
                )));
            }
        };
        rows.push(Row {
            line,
            reward: number(reward_col)?,
            terminal,
            next: next_cols
                .iter()
                .map(|&c| number(c))
                .collect::<Result<_, _>>()?,
        });
    }
    Ok(rows)
}

/// The rule's output for one row, after checking the row's values are in its domain.
fn compute(rule: &Rule, gamma: f64, row: &Row, file: &str) -> Result<Vec<f64>, CliError> {
    let bad = |what: String| CliError::new(format!("{file}: line {}: {what}", row.line));
    Ok(match rule {
        Rule::Td => vec![td_target(row.reward, row.terminal, row.next[0], gamma)],
        Rule::PsPlus(range) => {
            if !range.contains(row.reward) {
                return Err(bad(format!(
                    "reward {} is outside --reward-range [{}, {}]",
                    row.reward, range.lo, range.hi
                )));
            }
            if !(0.0..=1.0).contains(&row.next[0]) {
                return Err(bad(format!(
                    "next = {} is not a success probability in [0, 1]",
                    row.next[0]
                )));
            }
            vec![psplus_target(
                row.reward,
                row.terminal,
                row.next[0],
                gamma,
                *range,
            )]
        }
        Rule::HlGauss(support, sigma) => hl_gauss_project(
            td_target(row.reward, row.terminal, row.next[0], gamma),
            *support,
            *sigma,
        ),
        Rule::TwoHot(support) => two_hot(
            td_target(row.reward, row.terminal, row.next[0], gamma),
            *support,
        ),
        Rule::C51(support) => {
            let sum: f64 = row.next.iter().sum();
            if let Some(i) = row.next.iter().position(|&p| p < 0.0) {
                return Err(bad(format!("p{i} = {} is negative", row.next[i])));
            }
            if (sum - 1.0).abs() > 1e-6 {
                return Err(bad(format!(
                    "p0..p{} sum to {sum}, not 1 (tolerance 1e-6)",
                    support.atoms - 1
                )));
            }
            c51_project(&[row.reward], row.terminal, &row.next, gamma, *support)
        }
        Rule::Beta(range, floor) => {
            if !range.contains(row.reward) {
                return Err(bad(format!(
                    "reward {} is outside --reward-range [{}, {}]",
                    row.reward, range.lo, range.hi
                )));
            }
            let (a, b) = (row.next[0], row.next[1]);
            if !(a > 0.0 && b > 0.0) {
                return Err(bad(format!(
                    "alpha = {a}, beta = {b}: both must be positive"
                )));
            }
            let t = beta_target(
                row.reward,
                row.terminal,
                BetaMoments::of(a, b),
                gamma,
                *range,
                *floor,
            );
            vec![t.mean, t.var, t.nu, t.alpha, t.beta]
        }
    })
}

pub fn run(args: &TargetsArgs) -> CliResult {
    let (rule, gamma) = rule_from(args)?;
    let file = args.input.display().to_string();
    let rows = read_rows(&args.input, &rule.inputs())?;
    if rows.is_empty() {
        return Err(CliError::new(format!(
            "{file}: no rows after the header (nothing to compute)"
        )));
    }
    let outputs = rows
        .iter()
        .map(|row| {
            let out = compute(&rule, gamma, row, &file)?;
            // A target beyond f64 (e.g. r + γ·next overflowing) is not a number to write.
            match out.iter().position(|x| !x.is_finite()) {
                Some(i) => Err(CliError::new(format!(
                    "{file}: line {}: the target's {} is {} (the inputs overflow f64)",
                    row.line,
                    rule.outputs()[i],
                    out[i]
                ))),
                None => Ok(out),
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut text = rule.outputs().join(",");
    text.push('\n');
    for out in outputs {
        let cells: Vec<String> = out.iter().map(f64::to_string).collect();
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    match &args.output {
        Some(path) => std::fs::write(path, text)
            .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))?,
        None => std::io::stdout()
            .write_all(text.as_bytes())
            .map_err(|e| CliError::new(format!("standard output: {e}")))?,
    }
    Ok(ExitCode::SUCCESS)
}
