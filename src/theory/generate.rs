//! `successrl generate garnet|grid`: a family MDP written as MDP JSON (the format
//! `successrl solve` reads), with the uniform policy.

use crate::error::{CliError, CliResult};
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use successrl_tabular::Policy;
use successrl_tabular::families::{Family, GridReward, RangeChoice, RewardOptions};
use successrl_tabular::io::MdpFile;

#[derive(Subcommand)]
pub enum FamilyArgs {
    /// Garnet(n, m, b) with rewards uniform in [0, 1].
    Garnet {
        /// Number of states n.
        #[arg(long)]
        states: usize,
        /// Number of actions m.
        #[arg(long)]
        actions: usize,
        /// Next states per (state, action), b ≤ n.
        #[arg(long)]
        branching: usize,
        /// Absorbing states among the n (episodes end there).
        #[arg(long, default_value_t = 0)]
        terminal_states: usize,
    },
    /// A width × height grid (height 1: a chain) with the goal in the far corner.
    Grid {
        /// Columns.
        #[arg(long)]
        width: usize,
        /// Rows (1: a chain).
        #[arg(long)]
        height: usize,
        /// Probability of moving in a uniformly random direction instead.
        #[arg(long, default_value_t = 0.0)]
        slip: f64,
        /// dense: exp(−distance to the goal / ((w+h)/4)); sparse: the probability of
        /// stepping onto the goal.
        #[arg(long, value_enum, default_value_t = Reward::Dense)]
        reward: Reward,
        /// The goal is absorbing (episodes end there).
        #[arg(long)]
        goal_terminal: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Reward {
    Dense,
    Sparse,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Range {
    Tight,
    Symmetric,
}

#[derive(Args)]
pub struct GenerateArgs {
    #[command(subcommand)]
    family: FamilyArgs,
    /// Discount γ.
    #[arg(long, default_value_t = 0.9, global = true)]
    gamma: f64,
    /// Seeds the family's random draw.
    #[arg(long, default_value_t = 0, global = true)]
    seed: u64,
    /// Non-terminal rewards become scale · r + offset.
    #[arg(long, default_value_t = 1.0, global = true)]
    reward_scale: f64,
    /// See --reward-scale.
    #[arg(long, default_value_t = 0.0, global = true, allow_hyphen_values = true)]
    reward_offset: f64,
    /// Reward bounds: tight ([min(0, min r), max(0, max r)], Section 4.3) or symmetric
    /// ([−R, R], R = max |r|, Definition 4.1).
    #[arg(long, value_enum, default_value_t = Range::Tight, global = true)]
    range: Range,
    /// Output file (default: standard output).
    #[arg(long, global = true)]
    out: Option<PathBuf>,
}

pub fn run(args: &GenerateArgs) -> CliResult {
    let family = match args.family {
        FamilyArgs::Garnet {
            states,
            actions,
            branching,
            terminal_states,
        } => Family::Garnet {
            states,
            actions,
            branching,
            terminal_states,
        },
        FamilyArgs::Grid {
            width,
            height,
            slip,
            reward,
            goal_terminal,
        } => {
            let reward = match reward {
                Reward::Dense => GridReward::Dense,
                Reward::Sparse => GridReward::Sparse,
            };
            Family::Grid {
                width,
                height,
                slip,
                reward,
                goal_terminal,
            }
        }
    };
    let rewards = RewardOptions {
        scale: args.reward_scale,
        offset: args.reward_offset,
        range: match args.range {
            Range::Tight => RangeChoice::Tight,
            Range::Symmetric => RangeChoice::Symmetric,
        },
    };
    family.validate().map_err(CliError)?;
    rewards
        .validate()
        .map_err(|e| CliError::new(format!("--reward-scale/--reward-offset: {e}")))?;
    let mdp = family
        .generate(args.gamma, rewards, args.seed)
        .map_err(|e| CliError::new(format!("generated MDP is invalid: {e}")))?;
    let text = serde_json::to_string(&MdpFile::from_mdp(&mdp, &Policy::uniform(&mdp)))
        .expect("numbers serialise");
    match &args.out {
        Some(path) => std::fs::write(path, text + "\n")
            .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?,
        None => println!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
