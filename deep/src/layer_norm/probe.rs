//! One LayerNorm's forward and backward pass alone, by two implementations on one device:
//! how far apart their outputs and gradients are, and how long each takes. `successrl
//! bench layer-norm` uses it to check the fused kernels against the composed form and to
//! time them apart from the rest of the update.
//!
//! It stays in this crate because it draws, differentiates and reads back burn tensors,
//! and the CLI crate does not depend on burn. It is a benchmark instrument, not the
//! library's API, hence the non-default `probes` feature, which only the CLI turns on.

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

/// With a ReLU after the LayerNorm, outputs whose exact pre-activation `x̂γ + β` lies within
/// this of zero get no loss weight: two implementations that round differently may put such
/// a value on either side of the kink, and then their masks, and so every gradient, differ
/// there by a whole `∂L/∂y` (at MT80's 8 M elements a few do). The implementations' outputs
/// differ by about 1e-5 (BENCHMARKS.md, lever 3), so 1e-3 leaves a hundredfold margin and
/// weights all but about 0.1% of the elements.
pub const KINK_MARGIN: f64 = 1e-3;

/// The inputs `x` `[E, B, W]` (rows of different offsets and scales, as pre-activations
/// are), `γ`, `β` `[E, 1, W]` and the loss weights `R` `[E, B, W]`, from one seed; with
/// `relu`, `R` is zero where the pre-activation is within [`KINK_MARGIN`] of the kink.
fn draws(members: usize, rows: usize, width: usize, relu: bool, device: &Device) -> [Tensor<3>; 4] {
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
    let mut weights = uniform(members * rows * width);
    if relu {
        for (i, v) in pre_activations(&x, &gamma, &beta, rows, width)
            .into_iter()
            .enumerate()
        {
            if v.abs() < KINK_MARGIN {
                weights[i] = 0.0;
            }
        }
    }
    let t =
        |v: Vec<f32>, shape: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, shape), device);
    [
        t(x, [members, rows, width]),
        t(gamma, [members, 1, width]),
        t(beta, [members, 1, width]),
        t(weights, [members, rows, width]),
    ]
}

/// The LayerNorm's `x̂γ + β` of row-major `x` `[E, B, W]`, `γ`, `β` `[E, 1, W]`, in f64.
fn pre_activations(x: &[f32], gamma: &[f32], beta: &[f32], rows: usize, width: usize) -> Vec<f64> {
    let epsilon = crate::nets::LayerNorm::EPSILON;
    let mut out = Vec::with_capacity(x.len());
    for (r, row) in x.chunks(width).enumerate() {
        let e = r / rows;
        let n = width as f64;
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        let rstd = 1.0 / (var + epsilon).sqrt();
        for (w, &v) in row.iter().enumerate() {
            let k = e * width + w;
            out.push((v as f64 - mean) * rstd * gamma[k] as f64 + beta[k] as f64);
        }
    }
    out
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
/// times each over `reps` forward and backward passes after `warmup` untimed ones; `relu`:
/// both end in a ReLU (see [`KINK_MARGIN`]).
#[allow(clippy::too_many_arguments)]
pub fn compare(
    reference: Norm,
    candidate: Norm,
    relu: bool,
    members: usize,
    rows: usize,
    width: usize,
    warmup: usize,
    reps: usize,
    device: &Device,
) -> Result<Comparison, String> {
    let device = device.clone().autodiff();
    let inputs = draws(members, rows, width, relu, &device);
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

/// [`compare`] of the composed LayerNorm with the fused one, on a flex or `cuda` device; with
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
    if super::fused_runs_on(device) {
        let (reference, candidate): (Norm, Norm) = match relu {
            false => (super::composed, super::fused),
            true => (super::composed_relu, super::fused_relu),
        };
        return compare(
            reference, candidate, relu, members, rows, width, warmup, reps, device,
        );
    }
    let _ = (relu, members, rows, width, warmup, reps, device);
    Err("the fused LayerNorm runs on the flex and cuda backends only (`--backend cuda` of a `--features cuda` build without `fusion`)".into())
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
        let same = compare(composed, composed, false, 2, 5, 16, 0, 1, &device).unwrap();
        assert_eq!(same.max_difference, [0.0; 4]);
        assert!(same.max_reference.iter().all(|m| *m > 0.1), "{same:?}");
        assert!(same.seconds.iter().all(|s| *s > 0.0));
        fn other(x: Tensor<3>, g: Tensor<3>, b: Tensor<3>, _: f64) -> Tensor<3> {
            composed(x, g, b, 0.5)
        }
        let apart = compare(composed, other, false, 2, 5, 16, 0, 1, &device).unwrap();
        let r = apart.relative();
        assert!(r[0] > 1e-3 && r[1] > 1e-3, "{apart:?}");
    }

    /// With the ReLU the comparison still sees a wrong mask: a ReLU that passes the
    /// gradient where the output is zero (no mask at all) differs in every gradient.
    #[test]
    fn the_relu_comparison_sees_a_wrong_mask() {
        use crate::layer_norm::composed_relu;
        let device = Device::flex();
        let same = compare(composed_relu, composed_relu, true, 2, 8, 32, 0, 1, &device).unwrap();
        assert_eq!(same.max_difference, [0.0; 4]);
        fn unmasked(x: Tensor<3>, g: Tensor<3>, b: Tensor<3>, eps: f64) -> Tensor<3> {
            // The ReLU's values, the identity's gradient.
            let y = composed(x, g, b, eps);
            let relu = burn::tensor::activation::relu(y.clone());
            y.clone() + (relu - y).detach()
        }
        let apart = compare(composed_relu, unmasked, true, 2, 8, 32, 0, 1, &device).unwrap();
        let r = apart.relative();
        assert!(r[0] < 1e-6, "{apart:?}");
        assert!(r[1] > 1e-2 && r[2] > 1e-2 && r[3] > 1e-2, "{apart:?}");
    }

    /// Only the elements near the kink lose their loss weight, and they are few.
    #[test]
    fn the_kink_margin_clears_only_the_weights_near_the_kink() {
        let (members, rows, width) = (2, 64, 128);
        let device = Device::flex();
        let plain = draws(members, rows, width, false, &device).map(values);
        let masked = draws(members, rows, width, true, &device).map(values);
        assert_eq!(plain[..3], masked[..3]);
        let f32s = |v: &[f64]| v.iter().map(|&u| u as f32).collect::<Vec<_>>();
        let pre = pre_activations(
            &f32s(&plain[0]),
            &f32s(&plain[1]),
            &f32s(&plain[2]),
            rows,
            width,
        );
        let mut cleared = 0;
        for ((w, m), v) in plain[3].iter().zip(&masked[3]).zip(&pre) {
            match v.abs() < KINK_MARGIN {
                true => {
                    assert_eq!(*m, 0.0);
                    cleared += 1;
                }
                false => assert_eq!(w, m),
            }
        }
        // About 1e-3 of the 16 384 elements are that close to zero (density below 1).
        assert!(cleared < 100, "{cleared} weights cleared");
        // The draws put pre-activations on both sides of the kink.
        assert!(pre.iter().any(|v| *v > 0.5) && pre.iter().any(|v| *v < -0.5));
    }

    /// On flex the fused LayerNorm is the composed one's arithmetic: no difference at all.
    #[test]
    fn the_fused_comparison_on_flex_finds_no_difference() {
        for relu in [false, true] {
            let c = fused_against_composed(relu, 2, 16, 64, 0, 1, &Device::flex()).unwrap();
            assert_eq!(c.max_difference, [0.0; 4], "{c:?}");
            assert!(c.max_reference.iter().all(|m| *m > 0.1), "{c:?}");
        }
    }

    /// Why [`KINK_MARGIN`] exists, at MT80's shapes (heavy: `--ignored`): a LayerNorm that
    /// rounds differently (the variance as `E[x²] − μ²`) puts a pre-activation on the
    /// other side of the kink, and `∂L/∂x` then differs by a sixth of its largest value
    /// (0.90 of 5.2, the same element as the fused kernels' on the GPU); with the margin,
    /// the difference is rounding. At D4RL's shapes no element is that close.
    #[test]
    #[ignore]
    fn a_rounding_level_difference_flips_a_kink_only_without_the_margin() {
        use crate::layer_norm::composed_relu;
        fn other(x: Tensor<3>, g: Tensor<3>, b: Tensor<3>, eps: f64) -> Tensor<3> {
            let mean = x.clone().mean_dim(2);
            let var = x.clone().square().mean_dim(2) - mean.clone().square();
            let y = (x - mean) / var.add_scalar(eps).sqrt() * g + b;
            burn::tensor::activation::relu(y)
        }
        let device = Device::flex();
        let [without, with] = [false, true].map(|relu| {
            compare(composed_relu, other, relu, 1, 4096, 2048, 0, 1, &device)
                .unwrap()
                .relative()
        });
        assert!(without[0] < 1e-4 && without[1] > 0.1, "{without:?}");
        assert!(with.iter().all(|r| *r < 1e-4), "{with:?}");
    }
}
