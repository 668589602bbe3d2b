//! `successrl plot beta-targets`: the Section 4.6 moment-matched Beta target over
//! reward × next-state mean, for a fixed next-state concentration, with the region
//! where `ν*` sits at the floor marked.
//!
//! Why the floor binds: with `X` the three-branch mixture of the recursion (1 w.p. `p₊`,
//! 0 w.p. `p₋`, `Y ∼ Beta(μ', ν')` w.p. `γ`), `m*(1−m*) − v* = E[X(1−X)] =
//! γ μ'(1−μ') ν'/(ν'+1)`, so `ν* = E[X(1−X)]/Var X`. For `m* ≈ μ'` this is
//! `ν* ≈ γν'/(1 + (1−γ)ν') < ν'`: every backup loses concentration, so a critic
//! bootstrapping from its own Beta drifts down to the floor.

use super::heatmap::{Heatmap, heatmaps};
use crate::error::{CliError, CliResult};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use successrl_tabular::RewardRange;
use successrl_tabular::targets::{BetaMoments, beta_target};

/// The default next-state concentration, in floors.
const NEXT_NU_PER_FLOOR: f64 = 4.0;

#[derive(Args)]
pub struct BetaTargetsArgs {
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
    /// Reward range LO,HI = −R₋,R₊.
    #[arg(long, default_value = "-1,1", allow_hyphen_values = true)]
    reward_range: String,
    #[arg(long, default_value_t = 4.0)]
    nu_floor: f64,
    /// Concentration ν' = α' + β' of the next-state Beta (default: 4 × the floor, where
    /// the targets are mostly above the floor and the region where it binds shows; at
    /// ν' = floor every target is at the floor, since ν* < ν').
    #[arg(long)]
    next_nu: Option<f64>,
    /// Grid cells per axis.
    #[arg(long, default_value_t = 60)]
    resolution: usize,
    /// Output stem (writes STEM.png and STEM.svg).
    #[arg(long, default_value = "figures/beta-targets")]
    out: PathBuf,
}

pub fn run(args: &BetaTargetsArgs) -> CliResult {
    let bad = |m: String| CliError::new(m);
    if !(0.0..1.0).contains(&args.gamma) {
        return Err(bad(format!("--gamma {} is outside [0, 1)", args.gamma)));
    }
    let (lo, hi) = crate::theory::targets::pair("--reward-range", &args.reward_range)?;
    let range = RewardRange::new(lo, hi).map_err(|e| bad(format!("--reward-range: {e}")))?;
    let next_nu = args.next_nu.unwrap_or(NEXT_NU_PER_FLOOR * args.nu_floor);
    if !(args.nu_floor.is_finite() && args.nu_floor >= 0.0 && next_nu.is_finite() && next_nu > 0.0)
    {
        return Err(bad("--nu-floor must be ≥ 0 and --next-nu > 0".into()));
    }
    // Beyond a few thousand cells per axis a heatmap has more cells than pixels.
    if !(2..=4096).contains(&args.resolution) {
        return Err(bad(format!(
            "--resolution {} must be in 2..=4096",
            args.resolution
        )));
    }
    let k = args.resolution;
    let rewards: Vec<f64> = (0..k)
        .map(|j| lo + (hi - lo) * (j as f64 + 0.5) / k as f64)
        .collect();
    let means: Vec<f64> = (0..k).map(|i| (i as f64 + 0.5) / k as f64).collect();
    let (mut m, mut v, mut nu, mut floor) = (vec![], vec![], vec![], vec![]);
    for &mu in &means {
        let next = BetaMoments::of(mu * next_nu, (1.0 - mu) * next_nu);
        let row: Vec<_> = rewards
            .iter()
            .map(|&r| beta_target(r, false, next, args.gamma, range, args.nu_floor))
            .collect();
        m.push(row.iter().map(|t| t.mean).collect::<Vec<_>>());
        v.push(row.iter().map(|t| t.var).collect::<Vec<_>>());
        nu.push(row.iter().map(|t| t.nu).collect::<Vec<_>>());
        floor.push(
            row.iter()
                .map(|t| t.nu <= args.nu_floor)
                .collect::<Vec<_>>(),
        );
    }
    let at_floor = floor.iter().flatten().filter(|&&f| f).count() as f64 / (k * k) as f64;
    let panel = |title, values, colour_label| Heatmap {
        title,
        x_label: "reward r",
        y_label: "next-state Beta mean μ'",
        xs: &rewards,
        ys: &means,
        values,
        mask: Some(&floor),
        mask_label: "ν* at the floor",
        colour_label,
    };
    let titles = [
        "target mean m*".to_string(),
        "target variance v*".to_string(),
        format!("ν* (floor {}, next ν' = {next_nu})", args.nu_floor),
    ];
    let panels = [
        panel(&titles[0], &m, "m*"),
        panel(&titles[1], &v, "v*"),
        panel(&titles[2], &nu, "ν*"),
    ];
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| CliError::new(format!("{}: {e}", parent.display())))?;
    }
    heatmaps(&args.out, &panels).map_err(CliError::new)?;
    let worst = nu.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    println!(
        "γ = {}, range [{lo}, {hi}], next ν' = {next_nu}, floor {}: ν* at the floor in {:.1}% of the grid (max ν* = {worst:.3}); approximation γν'/(1+(1−γ)ν') = {:.3}",
        args.gamma,
        args.nu_floor,
        100.0 * at_floor,
        args.gamma * next_nu / (1.0 + (1.0 - args.gamma) * next_nu)
    );
    println!("wrote {}.png and .svg", args.out.display());
    Ok(ExitCode::SUCCESS)
}
