//! `successrl solve MDP.json`: exact evaluation in the original and the success MDP.

use crate::error::{CliError, CliResult};
use serde::Serialize;
use std::path::Path;
use std::process::ExitCode;
use successrl_tabular::SuccessMdp;
use successrl_tabular::evaluation::{evaluate_success, evaluate_value};
use successrl_tabular::io::load;
use successrl_tabular::linalg::Solver;

#[derive(Serialize)]
struct Solution {
    gamma: f64,
    reward_range: [f64; 2],
    value: Vec<f64>,
    success: Vec<f64>,
    q_value: Vec<Vec<f64>>,
    q_success: Vec<Vec<f64>>,
    /// `R₋/(R₋+R₊) + (1−γ)/(R₋+R₊) · V^π(s)` (Theorem 4.4).
    affine_prediction: Vec<f64>,
    /// Largest `|P^π(s⁺|·) − prediction|` over states and state-action pairs.
    theorem_4_4_max_error: f64,
}

pub fn run(path: &Path, json: bool) -> CliResult {
    let (mdp, policy) = load(path).map_err(CliError::new)?;
    let (m, gamma, range) = (mdp.actions(), mdp.gamma(), mdp.range());
    let values = evaluate_value(&mdp, &policy, Solver::Faer);
    let success = evaluate_success(&SuccessMdp::asymmetric(&mdp), &policy, Solver::Faer);
    let predict = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .map(|&x| range.value_to_success(x, gamma))
            .collect()
    };
    let affine_prediction = predict(&values.value);
    let error = success
        .success
        .iter()
        .zip(&affine_prediction)
        .chain(success.q_success.iter().zip(&predict(&values.q)))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let nest = |v: &[f64]| -> Vec<Vec<f64>> { v.chunks(m).map(<[f64]>::to_vec).collect() };
    let out = Solution {
        gamma,
        reward_range: [range.lo, range.hi],
        q_value: nest(&values.q),
        q_success: nest(&success.q_success),
        value: values.value,
        success: success.success,
        affine_prediction,
        theorem_4_4_max_error: error,
    };
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out).expect("plain numbers serialise")
        );
    } else {
        print_tables(path, &out);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_tables(path: &Path, s: &Solution) {
    println!(
        "{}: {} states, {} actions, γ = {}, reward range [{}, {}]",
        path.display(),
        s.value.len(),
        s.q_value.first().map_or(0, Vec::len),
        s.gamma,
        s.reward_range[0],
        s.reward_range[1]
    );
    println!(
        "{:>6} {:>14} {:>14} {:>14}",
        "state", "V^π(s)", "P^π(s⁺|s)", "Thm 4.4 pred."
    );
    for (i, ((v, p), a)) in s
        .value
        .iter()
        .zip(&s.success)
        .zip(&s.affine_prediction)
        .enumerate()
    {
        println!("{i:>6} {v:>14.8} {p:>14.10} {a:>14.10}");
    }
    println!(
        "{:>6} {:>6} {:>14} {:>14}",
        "state", "action", "Q^π(s,a)", "P^π(s⁺|s,a)"
    );
    for (i, (q, p)) in s.q_value.iter().zip(&s.q_success).enumerate() {
        for (a, (q, p)) in q.iter().zip(p).enumerate() {
            println!("{i:>6} {a:>6} {q:>14.8} {p:>14.10}");
        }
    }
    println!("Theorem 4.4 max error: {:.3e}", s.theorem_4_4_max_error);
}
