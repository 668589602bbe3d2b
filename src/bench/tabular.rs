//! `successrl bench tabular`: tabular critic updates per second for every rule through
//! the generic learner (`lab::run`), against a hand-written TD(0) loop on the same MDP
//! and sampling scheme in the same run (the reference for the learner's overhead).

use crate::error::{CliError, CliResult};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::process::ExitCode;
use std::time::Instant;
use successrl_tabular::families::{Family, RewardOptions};
use successrl_tabular::lab::{RunSpec, run};
use successrl_tabular::learners::Rule;
use successrl_tabular::targets::{BinSupport, CategoricalSupport};
use successrl_tabular::{Mdp, Policy};

#[derive(Args)]
pub struct TabularBench {
    /// Updates per rule (the categorical and β rules run a tenth of this).
    #[arg(long, default_value_t = 5_000_000)]
    steps: usize,
    /// Bins of the categorical rules.
    #[arg(long, default_value_t = 51)]
    bins: usize,
}

/// Hand-written TD(0) on a table with generative sampling: the same work as the generic
/// learner's TD (sample `(s, a)`, sample `s'`, expected next value under `π`, one step).
fn reference_td(mdp: &Mdp, pi: &Policy, steps: usize, lr: f64) -> f64 {
    let (n, m, gamma) = (mdp.states(), mdp.actions(), mdp.gamma());
    let mut q = vec![0.0; n * m];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for _ in 0..steps {
        let (s, a) = (rng.random_range(0..n), rng.random_range(0..m));
        let u: f64 = rng.random();
        let (mut t, mut acc) = (n - 1, 0.0);
        for (j, &p) in mdp.next(s, a).iter().enumerate() {
            acc += p;
            if u < acc {
                t = j;
                break;
            }
        }
        let next: f64 = if mdp.is_terminal(t) {
            0.0
        } else {
            (0..m).map(|b| pi.prob(t, b) * q[t * m + b]).sum()
        };
        let y = mdp.reward(s, a) + gamma * next;
        q[s * m + a] += lr * (y - q[s * m + a]);
    }
    q.iter().sum()
}

pub fn run_bench(args: &TabularBench) -> CliResult {
    if args.steps < 10 || args.bins < 2 {
        return Err(CliError::new(
            "--steps must be at least 10 and --bins at least 2",
        ));
    }
    let family = Family::Garnet {
        states: 30,
        actions: 4,
        branching: 3,
        terminal_states: 0,
    };
    let mdp = family
        .generate(0.9, RewardOptions::default(), 0)
        .map_err(CliError::new)?;
    let pi = Policy::uniform(&mdp);
    let start = Instant::now();
    let checksum = reference_td(&mdp, &pi, args.steps, 0.1);
    let reference = args.steps as f64 / start.elapsed().as_secs_f64();
    println!("Garnet 30×4 (branching 3), generative sampling, 1 thread");
    println!(
        "{:<14} {:>14} {:>12}   (checksum {checksum:.3})",
        "rule", "updates/s", "vs hand TD"
    );
    println!("{:<14} {:>14.3e} {:>12.2}", "hand-written", reference, 1.0);
    let atoms = CategoricalSupport::new(0.0, 10.0, args.bins).map_err(CliError::new)?;
    let bins = BinSupport::new(0.0, 10.0, args.bins).map_err(CliError::new)?;
    let rules = [
        Rule::Td,
        Rule::PsPlus,
        Rule::HlGauss {
            support: bins,
            sigma: bins.sigma(0.75).map_err(CliError::new)?,
        },
        Rule::C51 { support: atoms },
        Rule::TwoHot { support: atoms },
        Rule::BetaKl { nu_floor: 4.0 },
    ];
    for rule in rules {
        let steps = if rule.outputs() > 1 {
            args.steps / 10
        } else {
            args.steps
        };
        let spec = RunSpec {
            steps,
            checkpoints: 1,
            lr: 0.1,
            ..RunSpec::default()
        };
        let start = Instant::now();
        run(&mdp, &pi, rule, &spec, 0);
        let rate = steps as f64 / start.elapsed().as_secs_f64();
        println!(
            "{:<14} {:>14.3e} {:>12.2}",
            rule.name(),
            rate,
            rate / reference
        );
    }
    Ok(ExitCode::SUCCESS)
}
