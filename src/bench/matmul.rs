//! `successrl bench matmul`: the backend's matrix products alone, at a dense layer's three
//! shapes (forward `X·W`, input gradient `dY·Wᵀ`, weight gradient `Xᵀ·dY`), against
//! `benches/matmul_torch.py` doing the same products in the same run. It separates the
//! GEMM's throughput from the rest of the update (is the MT80 gap the products?).

use crate::error::{CliError, CliResult};
use clap::Args;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use successrl_deep::config::Config;
use successrl_deep::matmul_probe::time_products;
use successrl_deep::nets::Precision;

#[derive(Args)]
pub struct MatmulBench {
    /// Preset giving the shapes (rows = batch size, inner and outer = critic width).
    #[arg(long, default_value = "mt80")]
    preset: String,
    /// Override the rows (batch size).
    #[arg(long)]
    rows: Option<usize>,
    /// Override the width (a `width × width` weight).
    #[arg(long)]
    width: Option<usize>,
    /// Independent layers per product, as one batched product (an ensemble or population).
    #[arg(long, default_value_t = 1)]
    members: usize,
    /// Backend: flex (CPU), ndarray, cuda, tch (LibTorch CPU), tch-cuda (LibTorch GPU), or
    /// cublaslt (a CUDA build: NVIDIA's cuBLASLt on CUDA device 0, replayed from a CUDA
    /// graph; the products a dense layer could run at cuBLAS rate).
    #[arg(long, default_value = "flex")]
    backend: String,
    /// Number format of the operands: f32 or bf16 (the product of a bf16 dense layer).
    #[arg(long, default_value = "f32", value_parser = ["f32", "bf16"])]
    precision: String,
    /// Untimed products of each shape first (kernel compilation, autotuning).
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Timed products of each shape.
    #[arg(long, default_value_t = 20)]
    reps: usize,
    /// Also time benches/matmul_torch.py with this Python.
    #[arg(long)]
    python: Option<PathBuf>,
    /// PyTorch's device (cuda, cpu) and, for f32, whether it may use TF32.
    #[arg(long, default_value = "cpu")]
    torch_device: String,
    /// Let PyTorch use TF32 for f32 products (its `allow_tf32`), as burn-cuda may.
    #[arg(long)]
    tf32: bool,
}

#[derive(Deserialize)]
struct TorchTiming {
    tflops: Vec<f64>,
    torch: String,
}

/// The three products' `[m, k]·[k, n]` shapes for a `rows × width` input and a
/// `width × width` weight, in the order [`time_products`] returns them.
fn product_shapes(rows: usize, width: usize) -> [(usize, usize, usize); 3] {
    [
        (rows, width, width),
        (rows, width, width),
        (width, rows, width),
    ]
}

pub fn run(args: &MatmulBench) -> CliResult {
    let config = Config::preset(&args.preset).map_err(CliError)?;
    let rows = args.rows.unwrap_or(config.agent.batch_size);
    let width = args.width.unwrap_or(config.agent.critic.width);
    if rows == 0 || width == 0 || args.members == 0 || args.reps == 0 {
        return Err(CliError::new(
            "--rows, --width, --members and --reps must be positive",
        ));
    }
    // The input, weight, output and gradient of every member, f32.
    successrl_tabular::memory::check(
        &format!("--members {} --rows {rows} --width {width}", args.members),
        successrl_tabular::memory::product(&[args.members, rows.max(width), width, 4, 4]),
    )
    .map_err(CliError)?;
    let names = ["forward X·W", "input grad dY·Wᵀ", "weight grad Xᵀ·dY"];
    let precision = match args.precision.as_str() {
        "bf16" => Precision::Bf16,
        _ => Precision::F32,
    };
    let (ours, errors) = products(args, rows, width, precision)
        .map_err(|e| CliError::new(format!("backend {}: {e}", args.backend)))?;
    let torch = match &args.python {
        Some(py) => Some(torch(py, args, rows, width)?),
        None => None,
    };
    println!(
        "matmul {} backend {} ({}): {} member(s), rows {rows}, width {width}, {} reps",
        args.preset, args.backend, args.precision, args.members, args.reps
    );
    for (i, ((m, k, n), seconds)) in product_shapes(rows, width)
        .into_iter()
        .zip(ours)
        .enumerate()
    {
        let tflops = 2.0 * (args.members * m * k * n) as f64 / seconds / 1e12;
        let mut line = format!(
            "{:<18} [{m}x{k}]·[{k}x{n}]  successrl {tflops:>8.2} TFLOP/s",
            names[i]
        );
        if let Some(e) = errors {
            line.push_str(&format!("  (max error {:.1e} of max |C|)", e[i]));
        }
        match &torch {
            Some(t) => println!(
                "{line}  pytorch {:>8.2} TFLOP/s  ratio {:.2}",
                t.tflops[i],
                tflops / t.tflops[i]
            ),
            None => println!("{line}"),
        }
    }
    if let Some(t) = &torch {
        println!("pytorch {} on {}", t.torch, args.torch_device);
    }
    Ok(ExitCode::SUCCESS)
}

/// Seconds per product on the asked backend, and for cuBLASLt each product's error
/// against an f64 product on the host.
fn products(
    args: &MatmulBench,
    rows: usize,
    width: usize,
    precision: Precision,
) -> Result<([f64; 3], Option<[f64; 3]>), String> {
    if args.backend == "cublaslt" {
        #[cfg(feature = "cuda")]
        {
            let m = successrl_deep::matmul_probe::cublaslt::time_products(
                args.members,
                rows,
                width,
                precision,
                args.warmup,
                args.reps,
            )?;
            return Ok((m.seconds, Some(m.relative_error)));
        }
        #[cfg(not(feature = "cuda"))]
        return Err("cuBLASLt needs a CUDA build (cargo build --release --features cuda)".into());
    }
    let device = successrl_deep::backend::device(&args.backend)?;
    let s = time_products(
        args.members,
        rows,
        width,
        precision,
        args.warmup,
        args.reps,
        &device,
    )?;
    Ok((s, None))
}

fn torch(
    py: &Path,
    args: &MatmulBench,
    rows: usize,
    width: usize,
) -> Result<TorchTiming, CliError> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/matmul_torch.py");
    let s = |x: usize| x.to_string();
    let mut argv: Vec<String> = [
        ("--rows", s(rows)),
        ("--width", s(width)),
        ("--members", s(args.members)),
        ("--precision", args.precision.clone()),
        ("--device", args.torch_device.clone()),
        ("--warmup", s(args.warmup)),
        ("--reps", s(args.reps)),
    ]
    .into_iter()
    .flat_map(|(f, v)| [f.to_string(), v])
    .collect();
    if args.tf32 {
        argv.push("--tf32".into());
    }
    super::reference_json(py, script, &argv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weight_gradient_contracts_over_the_rows() {
        assert_eq!(product_shapes(64, 32)[2], (32, 64, 32));
    }
}
