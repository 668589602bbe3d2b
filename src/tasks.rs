//! `successrl tasks`: the benchmark tasks of the registry (`deep/src/env/tasks.toml`)
//! with dimensions, episode length, action repeat, reward range and dataset (`--sources`:
//! where the reward bounds and the reference scores come from).

use crate::error::{CliError, CliResult};
use clap::Args;
use std::process::ExitCode;
use successrl_deep::env::suites::{self, SUITES};

#[derive(Args)]
pub struct TasksArgs {
    /// Only this suite (d4rl, exorl, mt80, debug).
    #[arg(long)]
    suite: Option<String>,
    /// Also print where each reward bound and reference score comes from.
    #[arg(long)]
    sources: bool,
}

pub fn run(args: &TasksArgs) -> CliResult {
    let names: Vec<&str> = match &args.suite {
        Some(s) => vec![s.as_str()],
        None => SUITES.to_vec(),
    };
    for name in names {
        let tasks = suites::suite(name).map_err(CliError)?;
        println!("{name}: {}", suites::about(name).map_err(CliError)?);
        println!(
            "  {:<26} {:<26} {:>4} {:>4} {:>6} {:>3} {:>18} {:>6}  dataset",
            "task", "simulator id", "obs", "act", "steps", "rep", "reward range", "γ"
        );
        for t in &tasks {
            let gamma = t.discount.map_or("-".into(), |g| format!("{g:.3}"));
            println!(
                "  {:<26} {:<26} {:>4} {:>4} {:>6} {:>3} {:>18} {:>6}  {}",
                t.name,
                t.id,
                t.obs_dim,
                t.action_dim,
                t.episode_steps,
                t.action_repeat,
                format!("[{}, {}]", t.reward.lo, t.reward.hi),
                gamma,
                t.dataset.as_deref().unwrap_or("-")
            );
            if args.sources {
                println!("      reward bounds: {}", t.reward_source);
                if let (Some([lo, hi]), Some(source)) = (t.ref_scores, &t.ref_scores_source) {
                    println!("      reference scores [{lo}, {hi}]: {source}");
                }
            }
        }
        if let Some((o, a)) = tasks.first().and_then(|t| t.pad) {
            println!("  (multitask data pads observations to {o} and actions to {a})");
        }
        println!();
    }
    Ok(ExitCode::SUCCESS)
}
