//! `successrl bench …`: the benchmark commands, one module each, and the helpers they
//! share (the median of timed repetitions, a reference script's JSON line).

mod bridge;
mod dense;
mod layer_norm;
mod learn;
mod matmul;
mod sample;
mod solve;
mod tabular;
mod update;

use crate::error::{CliError, CliResult};
use clap::Subcommand;
use std::path::Path;
use std::process::Command;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Dense policy evaluation `(I − γP^π) V = r^π`: faer LU vs numpy.linalg.solve.
    Solve(solve::SolveBench),
    /// Tabular critic updates per second per rule, against a hand-written TD loop.
    Tabular(tabular::TabularBench),
    /// Deep agent gradient updates per second, against a PyTorch script in the same run.
    Update(update::UpdateBench),
    /// Simulator steps per second through the bridge, against in-process Python stepping.
    Bridge(bridge::BridgeBench),
    /// A dense layer's three matrix products alone (TFLOP/s), against PyTorch's.
    Matmul(matmul::MatmulBench),
    /// One LayerNorm's forward and backward pass: the fused CUDA kernels against the
    /// composed form (largest differences, and the time of each).
    LayerNorm(layer_norm::LayerNormBench),
    /// One dense layer's forward and backward pass: burn's products and the fused
    /// operation (cuBLASLt on CUDA), each against f64 arithmetic (errors, time of each).
    Dense(dense::DenseBench),
    /// Batches per second drawn from a multitask dataset, and resident memory.
    Sample(sample::SampleBench),
    /// Learning curves and training speed on MuJoCo tasks, against Stable-Baselines3's SAC.
    Learn(learn::LearnBench),
}

/// Runs `python script args…` (a reference script under `benches/`) and parses the one
/// JSON line it prints; a failure names the script with its stderr.
fn reference_json<T: serde::de::DeserializeOwned>(
    python: &Path,
    script: &str,
    args: &[String],
) -> Result<T, CliError> {
    let out = Command::new(python)
        .arg(script)
        .args(args)
        .output()
        .map_err(|e| CliError::new(format!("{}: {e}", python.display())))?;
    if !out.status.success() {
        return Err(CliError::new(format!(
            "{script} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    serde_json::from_slice(&out.stdout)
        .map_err(|e| CliError::new(format!("{script}: unreadable output ({e})")))
}

/// The median of timed repetitions (the upper one of an even count).
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

pub fn run(cmd: &BenchCommand) -> CliResult {
    match cmd {
        BenchCommand::Solve(args) => solve::run(args),
        BenchCommand::Tabular(args) => tabular::run_bench(args),
        BenchCommand::Update(args) => update::run(args),
        BenchCommand::Bridge(args) => bridge::run(args),
        BenchCommand::Matmul(args) => matmul::run(args),
        BenchCommand::LayerNorm(args) => layer_norm::run(args),
        BenchCommand::Dense(args) => dense::run(args),
        BenchCommand::Sample(args) => sample::run(args),
        BenchCommand::Learn(args) => learn::run(args),
    }
}
