//! `successrl bench layer-norm`: one LayerNorm's forward and backward pass alone (and one
//! of `ReLU(LN(x))`), the fused kernels (flex's or CUDA's) against the composed form on the same inputs:
//! the largest differences of the output and the three gradients (the check), and each
//! one's time (the benchmark), at a preset's shapes.

use crate::error::{CliError, CliResult};
use clap::Args;
use std::process::ExitCode;
use successrl_deep::layer_norm::probe::{Comparison, fused_against_composed};

#[derive(Args)]
pub struct LayerNormBench {
    #[command(flatten)]
    shape: super::LayerShape,
    /// Backend: the fused kernels run on flex (bit for bit the composed form) and cuda.
    #[arg(long, default_value = "cuda")]
    backend: String,
    /// Untimed passes of each first (kernel compilation).
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Timed passes of each.
    #[arg(long, default_value_t = 50)]
    reps: usize,
    /// Largest difference allowed, relative to the composed form's largest magnitude of
    /// each quantity; exit 1 if any exceeds it. On flex the fused form is the composed
    /// one's arithmetic, so there any difference at all fails.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
}

pub fn run(args: &LayerNormBench) -> CliResult {
    let (members, rows, width) = args.shape.resolve()?;
    if args.reps == 0 {
        return Err(CliError::new("--reps must be positive"));
    }
    if args.tolerance.is_nan() || args.tolerance <= 0.0 {
        return Err(CliError::new(format!(
            "--tolerance {} must be positive",
            args.tolerance
        )));
    }
    // x, y, R and the three inputs' gradients, f32, twice (both implementations).
    successrl_tabular::memory::check(
        &format!("--members {members} --rows {rows} --width {width}"),
        successrl_tabular::memory::product(&[members, rows, width, 12, 4]),
    )
    .map_err(CliError)?;
    let device = successrl_deep::backend::device(&args.backend).map_err(CliError)?;
    println!(
        "layer-norm {} backend {}: {members} member(s), rows {rows}, width {width}, {} reps",
        args.shape.preset, args.backend, args.reps
    );
    let exact = successrl_deep::backend::is_flex(&device);
    // The LayerNorm alone and with the ReLU after it (the networks' `LN → ReLU`).
    let mut within = true;
    for (relu, form) in [(false, "LN"), (true, "ReLU(LN)")] {
        let c = fused_against_composed(relu, members, rows, width, args.warmup, args.reps, &device)
            .map_err(|e| CliError::new(format!("backend {}: {form}: {e}", args.backend)))?;
        let relative = c.relative();
        for (i, name) in Comparison::QUANTITIES.iter().enumerate() {
            println!(
                "{form:<8} {name:<10} max |fused - composed| {:.3e}  relative {:.3e}",
                c.max_difference[i], relative[i]
            );
        }
        let [composed, fused] = c.seconds.map(|s| s * 1e6);
        println!(
            "{form:<8} forward+backward  composed {composed:.1} us  fused {fused:.1} us  speed-up {:.2}x",
            composed / fused
        );
        within &= match exact {
            true => c.max_difference == [0.0; 4],
            false => relative.iter().all(|r| *r <= args.tolerance),
        };
    }
    match within {
        true => Ok(ExitCode::SUCCESS),
        false => {
            match exact {
                true => {
                    eprintln!("layer-norm: on flex the fused form differs from the composed one")
                }
                false => eprintln!(
                    "layer-norm: a difference exceeds --tolerance {}",
                    args.tolerance
                ),
            }
            Ok(ExitCode::from(1))
        }
    }
}
