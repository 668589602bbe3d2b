//! Timing a dense layer's three matrix products on a device (forward `X·W`, input gradient
//! `dY·Wᵀ`, weight gradient `Xᵀ·dY`), apart from the rest of the update: `successrl bench
//! matmul` uses it to tell whether an update is slow in its GEMMs.
//!
//! It stays in this crate because it builds burn tensors (a [`Dense`] layer's weights,
//! bf16 casts, strided transposes), and the CLI crate does not depend on burn; the
//! arithmetic around it (the shapes, TFLOP/s) is the bench's. It is a benchmark
//! instrument, not the library's API, hence the non-default `probes` feature, which only
//! the CLI turns on.

#[cfg(feature = "cuda")]
pub mod cublaslt;

use crate::backend::Device;
use crate::nets::{Dense, Precision};
use burn::tensor::{FloatDType, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Seconds per product for a `rows × width` input and a `width × width` weight, in the
/// order forward `[rows, width]·[width, width]`, input gradient `[rows, width]·[width,
/// width]ᵀ`, weight gradient `[rows, width]ᵀ·[rows, width]`, each timed over `reps`
/// products after `warmup` untimed ones, between device synchronisations. The transposes
/// are strided views of the stored operands, as autodiff makes them, not copies. With
/// `members` > 1 each product is one batched product over that many independent layers
/// (a critic ensemble or a population of seeds as one kernel).
pub fn time_products(
    members: usize,
    rows: usize,
    width: usize,
    precision: Precision,
    warmup: usize,
    reps: usize,
    device: &Device,
) -> Result<[f64; 3], String> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    // Operands drawn as a dense layer's weights, so their values are of realistic size.
    let mut draw = |r: usize, c: usize| -> Tensor<3> {
        let t = Dense::new(members, r, c, precision, &mut rng, device)
            .weight
            .val();
        match precision {
            Precision::Bf16 => t.cast(FloatDType::BF16),
            Precision::F32 => t,
        }
    };
    let (x, w, dy) = (draw(rows, width), draw(width, width), draw(rows, width));
    let sync = || device.sync().map_err(|e| format!("device: {e:?}"));
    let mut seconds = [0.0; 3];
    for (i, s) in seconds.iter_mut().enumerate() {
        let product = || match i {
            0 => x.clone().matmul(w.clone()),
            1 => dy.clone().matmul(w.clone().transpose()),
            _ => x.clone().transpose().matmul(dy.clone()),
        };
        for _ in 0..warmup {
            drop(product());
        }
        sync()?;
        let start = Instant::now();
        for _ in 0..reps {
            drop(product());
        }
        sync()?;
        *s = start.elapsed().as_secs_f64() / reps.max(1) as f64;
    }
    Ok(seconds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_are_timed_on_the_cpu_at_both_precisions() {
        let device = Device::flex();
        for precision in [Precision::F32, Precision::Bf16] {
            for members in [1, 3] {
                let s = time_products(members, 64, 32, precision, 1, 2, &device).unwrap();
                assert!(
                    s.iter().all(|t| t.is_finite() && *t > 0.0),
                    "{precision:?}: {s:?}"
                );
            }
        }
    }
}
