//! `successrl bench dense`: one dense layer's forward and backward pass alone, burn's
//! composed products and the fused operation (cuBLASLt on CUDA) on the same inputs, each
//! against an f64 product of the same inputs on the host: the largest errors of the output
//! and the three gradients (the check), and each one's time (the benchmark), at a preset's
//! hidden-layer shapes.

use crate::error::{CliError, CliResult};
use clap::Args;
use std::process::ExitCode;
use successrl_deep::dense::probe::{DenseFn, QUANTITIES, errors};
use successrl_deep::nets::Precision;

#[derive(Args)]
pub struct DenseBench {
    #[command(flatten)]
    shape: super::LayerShape,
    /// Number format of the products: f32 (TF32 tensor cores on CUDA) or bf16.
    #[arg(long, value_enum, default_value = "f32")]
    precision: PrecisionArg,
    /// Backend (the fused operation is cuBLASLt on cuda, burn's products on flex).
    #[arg(long, default_value = "cuda")]
    backend: String,
    /// Untimed passes of each first.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Timed passes of each.
    #[arg(long, default_value_t = 20)]
    reps: usize,
    /// Largest error of the fused operation allowed, relative to each quantity's largest
    /// exact magnitude; exit 1 if any exceeds it. Default: 2e-3 for f32 (TF32 rounds
    /// operands to 10 bits), 2e-2 for bf16 (7 bits).
    #[arg(long)]
    tolerance: Option<f64>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum PrecisionArg {
    F32,
    Bf16,
}

pub fn run(args: &DenseBench) -> CliResult {
    let (members, rows, width) = args.shape.resolve()?;
    if args.reps == 0 {
        return Err(CliError::new("--reps must be positive"));
    }
    let (precision, default_tolerance) = match args.precision {
        PrecisionArg::F32 => (Precision::F32, 2e-3),
        PrecisionArg::Bf16 => (Precision::Bf16, 2e-2),
    };
    let tolerance = args.tolerance.unwrap_or(default_tolerance);
    if tolerance.is_nan() || tolerance <= 0.0 {
        return Err(CliError::new(format!(
            "--tolerance {tolerance} must be positive"
        )));
    }
    // x, y, R and the three gradients in f32, for two implementations, plus the host's
    // f64 copies.
    successrl_tabular::memory::check(
        &format!("--members {members} --rows {rows} --width {width}"),
        successrl_tabular::memory::product(&[members, rows.max(width), width, 16, 4]),
    )
    .map_err(CliError)?;
    let device = successrl_deep::backend::device(&args.backend).map_err(CliError)?;
    let fused_in_effect = successrl_deep::dense::in_effect(&device).name();
    println!(
        "dense {} backend {} ({} products; {fused_in_effect} in the networks): {members} member(s), rows {rows}, {width} -> {width}, {} reps",
        args.shape.preset,
        args.backend,
        match precision {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        },
        args.reps
    );
    let candidates: [DenseFn; 2] = [
        successrl_deep::dense::composed,
        successrl_deep::dense::fused,
    ];
    let e = errors(
        &candidates,
        [members, rows, width, width],
        precision,
        args.warmup,
        args.reps,
        &device,
    )
    .map_err(|e| CliError::new(format!("backend {}: {e}", args.backend)))?;
    for (q, name) in QUANTITIES.iter().enumerate() {
        println!(
            "{name:<6} error vs f64, relative to its largest value: composed {:.3e}  fused {:.3e}",
            e[0].relative[q], e[1].relative[q]
        );
    }
    let [composed, fused] = [e[0].seconds, e[1].seconds].map(|s| s * 1e6);
    println!(
        "forward+backward  composed {composed:.1} us  fused {fused:.1} us  speed-up {:.2}x",
        composed / fused
    );
    match e[1].relative.iter().all(|r| *r <= tolerance) {
        true => Ok(ExitCode::SUCCESS),
        false => {
            eprintln!("dense: an error of the fused operation exceeds --tolerance {tolerance}");
            Ok(ExitCode::from(1))
        }
    }
}
