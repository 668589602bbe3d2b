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
use clap::{Args, Subcommand};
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

/// One layer's shapes from a preset, each overridable: the arguments of the benches that
/// time one layer alone (`bench layer-norm`, `bench dense`).
#[derive(Args)]
struct LayerShape {
    /// Preset giving the shapes (rows = batch size, width = critic width, members = critics).
    #[arg(long, default_value = "d4rl")]
    preset: String,
    /// Override the rows (batch size).
    #[arg(long)]
    rows: Option<usize>,
    /// Override the width.
    #[arg(long)]
    width: Option<usize>,
    /// Override the members (critics side by side).
    #[arg(long)]
    members: Option<usize>,
}

impl LayerShape {
    /// `(members, rows, width)`, each positive.
    fn resolve(&self) -> Result<(usize, usize, usize), CliError> {
        let config = successrl_deep::config::Config::preset(&self.preset).map_err(CliError)?;
        let rows = self.rows.unwrap_or(config.agent.batch_size);
        let width = self.width.unwrap_or(config.agent.critic.width);
        let members = self.members.unwrap_or(config.agent.critics);
        if rows == 0 || width == 0 || members == 0 {
            return Err(CliError::new(
                "--rows, --width and --members must be positive",
            ));
        }
        Ok((members, rows, width))
    }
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
