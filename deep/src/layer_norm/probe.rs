//! One LayerNorm's forward and backward pass alone, by two implementations on one device:
//! how far apart their outputs and gradients are, and how long each takes. `successrl
//! bench layer-norm` uses it to check the fused kernels against the composed form and to
//! time them apart from the rest of the update.

use crate::backend::Device;
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// A LayerNorm implementation: `(x, γ, β, ε) ↦ y`.
pub type Norm = fn(Tensor<3>, Tensor<3>, Tensor<3>, f64) -> Tensor<3>;

/// The largest absolute difference between two implementations' `y`, `∂L/∂x`, `∂L/∂γ`,
/// `∂L/∂β` (in that order, for `L = Σ y ⊙ R` with a fixed random `R`), the largest
/// magnitude of the reference's, and each implementation's seconds per forward and
/// backward pass.
#[derive(Clone, Debug)]
pub struct Comparison {
    pub max_difference: [f64; 4],
    pub max_reference: [f64; 4],
    pub seconds: [f64; 2],
}

impl Comparison {
    /// The names of [`Comparison::max_difference`]'s entries.
    pub const QUANTITIES: [&'static str; 4] = ["y", "dL/dx", "dL/dgamma", "dL/dbeta"];

    /// Each difference relative to the reference's largest magnitude.
    pub fn relative(&self) -> [f64; 4] {
        std::array::from_fn(|i| {
            self.max_difference[i] / self.max_reference[i].max(f64::MIN_POSITIVE)
        })
    }
}

/// The inputs `x` `[E, B, W]` (rows of different offsets and scales, as pre-activations
/// are), `γ`, `β` `[E, 1, W]` and the loss weights `R` `[E, B, W]`, from one seed.
fn draws(members: usize, rows: usize, width: usize, device: &Device) -> [Tensor<3>; 4] {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut uniform =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
    let noise = uniform(members * rows * width);
    let shift = uniform(members * rows);
    let x: Vec<f32> = noise
        .iter()
        .enumerate()
        .map(|(i, u)| {
            let s = shift[i / width];
            3.0 * s + (1.5 + s) * u
        })
        .collect();
    let gamma: Vec<f32> = uniform(members * width)
        .iter()
        .map(|u| 1.0 + 0.5 * u)
        .collect();
    let beta = uniform(members * width);
    let weights = uniform(members * rows * width);
    let t =
        |v: Vec<f32>, shape: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, shape), device);
    [
        t(x, [members, rows, width]),
        t(gamma, [members, 1, width]),
        t(beta, [members, 1, width]),
        t(weights, [members, rows, width]),
    ]
}

/// `y` and the three gradients of `norm` on `device`'s autodiff device.
fn pass(norm: Norm, inputs: &[Tensor<3>; 4], epsilon: f64) -> [Tensor<3>; 4] {
    let [x, gamma, beta, weights] = inputs.clone().map(|t| t.require_grad());
    let y = norm(x.clone(), gamma.clone(), beta.clone(), epsilon);
    let grads = (y.clone() * weights.detach()).sum().backward();
    let grad = |t: &Tensor<3>| t.grad(&grads).expect("a tracked input has a gradient");
    [y.inner(), grad(&x), grad(&gamma), grad(&beta)]
}

fn values(t: Tensor<3>) -> Vec<f64> {
    t.into_data()
        .convert::<f64>()
        .try_into_vec()
        .expect("f64 values")
}

/// Compares `candidate` with `reference` at `[members, rows, width]` on `device`, and
/// times each over `reps` forward and backward passes after `warmup` untimed ones.
#[allow(clippy::too_many_arguments)]
pub fn compare(
    reference: Norm,
    candidate: Norm,
    members: usize,
    rows: usize,
    width: usize,
    warmup: usize,
    reps: usize,
    device: &Device,
) -> Result<Comparison, String> {
    let device = device.clone().autodiff();
    let inputs = draws(members, rows, width, &device);
    let epsilon = crate::nets::LayerNorm::EPSILON;
    let a = pass(reference, &inputs, epsilon).map(values);
    let b = pass(candidate, &inputs, epsilon).map(values);
    let mut max_difference = [0.0; 4];
    let mut max_reference = [0.0; 4];
    for i in 0..4 {
        let name = Comparison::QUANTITIES[i];
        if a[i].len() != b[i].len() {
            return Err(format!(
                "{name}: {} values against {}",
                a[i].len(),
                b[i].len()
            ));
        }
        // `f64::max` would pass over a NaN: every value must be finite on both sides.
        if a[i].iter().chain(&b[i]).any(|v| !v.is_finite()) {
            return Err(format!("{name}: non-finite values"));
        }
        for (u, v) in a[i].iter().zip(&b[i]) {
            max_difference[i] = f64::max(max_difference[i], (u - v).abs());
            max_reference[i] = f64::max(max_reference[i], u.abs());
        }
    }
    let sync = || device.sync().map_err(|e| format!("device: {e:?}"));
    let mut seconds = [0.0; 2];
    for (norm, s) in [reference, candidate].into_iter().zip(&mut seconds) {
        for _ in 0..warmup {
            drop(pass(norm, &inputs, epsilon));
        }
        sync()?;
        let start = Instant::now();
        for _ in 0..reps {
            drop(pass(norm, &inputs, epsilon));
        }
        sync()?;
        *s = start.elapsed().as_secs_f64() / reps.max(1) as f64;
    }
    Ok(Comparison {
        max_difference,
        max_reference,
        seconds,
    })
}

/// [`compare`] of the composed LayerNorm with the fused one, on a `cuda` device; with
/// `relu`, of `ReLU(LN(x))` (the composed form then burn's `relu`, against the fused
/// kernels with their ReLU).
#[allow(clippy::too_many_arguments)]
pub fn fused_against_composed(
    relu: bool,
    members: usize,
    rows: usize,
    width: usize,
    warmup: usize,
    reps: usize,
    device: &Device,
) -> Result<Comparison, String> {
    #[cfg(all(feature = "cuda", not(feature = "fusion")))]
    if super::on_cube(device) {
        let (reference, candidate): (Norm, Norm) = match relu {
            false => (super::composed, super::fused),
            true => (super::composed_relu, super::fused_relu),
        };
        return compare(
            reference, candidate, members, rows, width, warmup, reps, device,
        );
    }
    let _ = (relu, members, rows, width, warmup, reps, device);
    Err("the fused LayerNorm runs on the cuda backend only (`--backend cuda` of a `--features cuda` build)".into())
}

#[cfg(test)]
mod tests {
    use super::super::composed;
    use super::*;

    /// The comparison finds a difference where there is one and none where there is
    /// none: the composed form against itself is exact, against a LayerNorm with another
    /// ε it differs in `y` and in `∂L/∂x`.
    #[test]
    fn the_comparison_measures_differences() {
        let device = Device::flex();
        let same = compare(composed, composed, 2, 5, 16, 0, 1, &device).unwrap();
        assert_eq!(same.max_difference, [0.0; 4]);
        assert!(same.max_reference.iter().all(|m| *m > 0.1), "{same:?}");
        assert!(same.seconds.iter().all(|s| *s > 0.0));
        fn other(x: Tensor<3>, g: Tensor<3>, b: Tensor<3>, _: f64) -> Tensor<3> {
            composed(x, g, b, 0.5)
        }
        let apart = compare(composed, other, 2, 5, 16, 0, 1, &device).unwrap();
        let r = apart.relative();
        assert!(r[0] > 1e-3 && r[1] > 1e-3, "{apart:?}");
    }

    #[test]
    fn the_fused_comparison_refuses_a_cpu_device() {
        for relu in [false, true] {
            let err = fused_against_composed(relu, 1, 4, 8, 0, 1, &Device::flex()).unwrap_err();
            assert!(err.contains("cuda"), "{err}");
        }
    }
}
