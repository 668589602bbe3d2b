//! `successrl bench solve`: exact policy evaluation of a dense random MDP with faer,
//! against `numpy.linalg.solve` on the same matrix in the same run.

use super::median;
use crate::error::{CliError, CliResult};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use std::path::PathBuf;
use std::process::{Command, ExitCode};
use std::time::Instant;
use successrl_tabular::linalg::{Solver, solve};

#[derive(Args)]
pub struct SolveBench {
    /// Comma-separated numbers of states.
    #[arg(long, value_delimiter = ',', default_value = "500,1000,2000")]
    states: Vec<usize>,
    /// Timed repetitions per size (the median is reported).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Discount of the random MDP.
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
    /// Seeds the random MDP and its policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Python with numpy (default: .venv/bin/python of the checkout if present, else python3).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Time faer only.
    #[arg(long)]
    no_numpy: bool,
}

/// What `benches/solve_numpy.py` prints.
#[derive(Deserialize)]
struct NumpyTiming {
    median_s: f64,
    numpy: String,
    blas: String,
}

/// `I − γP^π` (row-major) and `r^π` of a dense random MDP under a fixed policy.
fn random_system(n: usize, gamma: f64, rng: &mut impl Rng) -> (Vec<f64>, Vec<f64>) {
    let mut a = vec![0.0; n * n];
    for row in a.chunks_mut(n) {
        let w: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
        let total: f64 = w.iter().sum();
        for (x, wi) in row.iter_mut().zip(w) {
            *x = -gamma * wi / total;
        }
    }
    for i in 0..n {
        a[i * n + i] += 1.0;
    }
    let b = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    (a, b)
}

fn write_f64(path: &PathBuf, xs: &[f64]) -> Result<(), CliError> {
    let bytes: Vec<u8> = xs.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes)
        .map_err(|e| CliError::new(format!("{}: cannot write: {e}", path.display())))
}

fn default_python() -> PathBuf {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if venv.exists() {
        venv
    } else {
        PathBuf::from("python3")
    }
}

fn numpy_timing(
    python: &PathBuf,
    a: &[f64],
    b: &[f64],
    reps: usize,
) -> Result<(NumpyTiming, Vec<f64>), CliError> {
    let dir = std::env::temp_dir().join(format!("successrl-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| CliError::new(format!("{}: {e}", dir.display())))?;
    let (pa, pb, px) = (dir.join("a.f64"), dir.join("b.f64"), dir.join("x.f64"));
    write_f64(&pa, a)?;
    write_f64(&pb, b)?;
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/solve_numpy.py");
    // OPENBLAS_CORETYPE/OPENBLAS_L2_SIZE are set on some machines for old OpenBLAS
    // builds and slow a current numpy down; the reference runs without them.
    let output = Command::new(python)
        .arg(&script)
        .args([&pa, &pb, &px])
        .arg(b.len().to_string())
        .arg(reps.to_string())
        .env_remove("OPENBLAS_CORETYPE")
        .env_remove("OPENBLAS_L2_SIZE")
        .output()
        .map_err(|e| {
            CliError::new(format!(
                "cannot run {}: {e} (use --python or --no-numpy)",
                python.display()
            ))
        })?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let last = stderr.lines().last().unwrap_or("").to_string();
        return Err(CliError::new(format!(
            "{} failed: {last} (is numpy installed? `make bench-setup`)",
            script.display()
        )));
    }
    let timing: NumpyTiming = serde_json::from_slice(&output.stdout)
        .map_err(|e| CliError::new(format!("{}: unexpected output: {e}", script.display())))?;
    let raw = std::fs::read(&px).map_err(|e| CliError::new(format!("{}: {e}", px.display())))?;
    let x = raw
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    Ok((timing, x))
}

pub fn run(args: &SolveBench) -> CliResult {
    if args.reps == 0 || args.states.contains(&0) {
        return Err(CliError::new(
            "--reps and every --states entry must be positive",
        ));
    }
    if !(0.0..1.0).contains(&args.gamma) {
        return Err(CliError::new(format!(
            "--gamma {} is outside [0, 1)",
            args.gamma
        )));
    }
    for &n in &args.states {
        // The dense matrix, its LU factors and the copy numpy receives.
        successrl_tabular::memory::check(
            &format!("--states {n}"),
            successrl_tabular::memory::product(&[n, n, 8, 3]),
        )
        .map_err(CliError)?;
    }
    let python = args.python.clone().unwrap_or_else(default_python);
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    println!(
        "dense policy evaluation, γ = {}, median of {} runs, {threads} threads",
        args.gamma, args.reps
    );
    println!(
        "{:>6} {:>12} {:>12} {:>12} {:>12}",
        "states", "faer s", "numpy s", "faer/numpy", "max |Δx|"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut backend = None;
    for &n in &args.states {
        let (a, b) = random_system(n, args.gamma, &mut rng);
        let mut times = Vec::with_capacity(args.reps);
        let mut x = Vec::new();
        for _ in 0..args.reps {
            let start = Instant::now();
            x = solve(Solver::Faer, &a, &b);
            times.push(start.elapsed().as_secs_f64());
        }
        let faer_s = median(times);
        if args.no_numpy {
            println!("{n:>6} {faer_s:>12.5} {:>12} {:>12} {:>12}", "-", "-", "-");
            continue;
        }
        let (timing, x_np) = numpy_timing(&python, &a, &b, args.reps)?;
        let dx = x
            .iter()
            .zip(&x_np)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        println!(
            "{n:>6} {faer_s:>12.5} {:>12.5} {:>12.3} {dx:>12.2e}",
            timing.median_s,
            faer_s / timing.median_s
        );
        backend = Some(format!("numpy {} ({})", timing.numpy, timing.blas));
    }
    if let Some(b) = backend {
        println!("reference: {b}");
    }
    Ok(ExitCode::SUCCESS)
}
