//! `successrl verify`: every check of `successrl_tabular::checks` on random MDPs.

use crate::error::{CliError, CliResult};
use serde::Serialize;
use std::process::ExitCode;
use std::time::Instant;
use successrl_tabular::checks::{self, CheckResult};

#[derive(Serialize)]
struct Report {
    mdps: usize,
    seed: u64,
    checks: Vec<CheckResult>,
}

pub fn run(mdps: usize, seed: u64, json: bool) -> CliResult {
    if mdps == 0 {
        return Err(CliError::new("--mdps must be at least 1"));
    }
    // Each random case holds dense tables of at most 60 states and 6 actions.
    successrl_tabular::memory::check(
        &format!("--mdps {mdps}"),
        successrl_tabular::memory::product(&[mdps, 60 * 6 * 61 * 8]),
    )
    .map_err(CliError)?;
    let cases = checks::random_cases(mdps, seed);
    let all = checks::all();
    let mut results = Vec::with_capacity(all.len());
    for check in &all {
        let start = Instant::now();
        let result = checks::run(check, &cases);
        if !json {
            eprintln!("  {} ({:.1} s)", check.name, start.elapsed().as_secs_f64());
        }
        results.push(result);
    }
    let failed = results.iter().filter(|r| !r.passed).count();
    if json {
        let report = Report {
            mdps,
            seed,
            checks: results,
        };
        println!(
            "{}",
            serde_json::to_string_pretty(&report).expect("plain data serialises")
        );
    } else {
        println!("{mdps} random MDPs, seed {seed}");
        println!(
            "{:<34} {:>12} {:>10} {:<15} {:>4}",
            "check", "max error", "tolerance", "unit", "pass"
        );
        for r in &results {
            println!(
                "{:<34} {:>12.3e} {:>10.0e} {:<15} {:>4}",
                r.name,
                r.max_error,
                r.tolerance,
                r.unit,
                if r.passed { "yes" } else { "NO" }
            );
            if !r.passed {
                println!("    worst: {}", r.worst);
            }
        }
        if failed == 0 {
            println!("all {} checks passed", results.len());
        } else {
            println!("{failed} of {} checks FAILED", results.len());
        }
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
