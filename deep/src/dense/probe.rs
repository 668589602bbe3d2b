//! One dense layer's forward and backward pass alone, by each implementation on one
//! device, against the exact arithmetic: how far each one's output and gradients are from
//! an f64 product of the same f32 inputs on the host, and how long each takes. `successrl
//! bench dense` uses it to check the cuBLASLt products against the f64 arithmetic next to
//! burn's own, at a preset's shapes.
//!
//! A benchmark instrument, not the library's API (the non-default `probes` feature, as
//! [`crate::layer_norm::probe`]).

use super::Precision;
use burn::tensor::Device;
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// A dense layer implementation: `(x, W, b, precision) ↦ x·W + b`.
pub type DenseFn = fn(Tensor<3>, Tensor<3>, Tensor<3>, Precision) -> Tensor<3>;

/// The names of [`Errors::relative`]'s entries.
pub const QUANTITIES: [&str; 4] = ["y", "dL/dx", "dL/dW", "dL/db"];

/// One implementation's largest error against the f64 arithmetic, per quantity of
/// [`QUANTITIES`] (for `L = Σ y ⊙ R` with a fixed random `R`), relative to the largest
/// exact magnitude; and its seconds per forward and backward pass.
#[derive(Clone, Debug)]
pub struct Errors {
    pub relative: [f64; 4],
    pub seconds: f64,
}

/// Rows (of `y`, `∂L/∂x`) and input rows (of `∂L/∂W`) the f64 reference computes: every
/// `n / SAMPLES`-th, so the host's work stays small at MT80's shapes.
const SAMPLES: usize = 16;

/// The inputs `x` `[E, B, in]`, `W` `[E, in, out]`, `b` `[E, 1, out]` (PyTorch's `nn.Linear`
/// scale) and loss weights `R` `[E, B, out]`, from one seed, as host values.
struct Draws {
    shape: [usize; 4],
    x: Vec<f32>,
    w: Vec<f32>,
    b: Vec<f32>,
    r: Vec<f32>,
}

impl Draws {
    fn new([e, rows, inputs, outputs]: [usize; 4]) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let k = 1.0 / (inputs as f32).sqrt();
        let mut uniform = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| (rng.random::<f32>() * 2.0 - 1.0) * scale)
                .collect()
        };
        Self {
            shape: [e, rows, inputs, outputs],
            x: uniform(e * rows * inputs, 1.0),
            w: uniform(e * inputs * outputs, k),
            b: uniform(e * outputs, k),
            r: uniform(e * rows * outputs, 1.0),
        }
    }

    fn tensors(&self, device: &Device) -> [Tensor<3>; 4] {
        let [e, rows, i, o] = self.shape;
        let t = |v: &[f32], shape: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), shape), device)
        };
        [
            t(&self.x, [e, rows, i]),
            t(&self.w, [e, i, o]),
            t(&self.b, [e, 1, o]),
            t(&self.r, [e, rows, o]),
        ]
    }

    /// The exact values at the sampled positions, in the order [`Self::sampled`] reads an
    /// implementation's: `y` and `∂L/∂x` at the sampled rows, `∂L/∂W` at the sampled input
    /// rows, `∂L/∂b` whole.
    fn exact(&self) -> [Vec<f64>; 4] {
        let [e, rows, inputs, outputs] = self.shape;
        let f = |v: f32| f64::from(v);
        let (x, w, b, r) = (&self.x, &self.w, &self.b, &self.r);
        let mut out: [Vec<f64>; 4] = Default::default();
        for m in 0..e {
            for row in sampled(rows) {
                let xr = &x[(m * rows + row) * inputs..][..inputs];
                let rr = &r[(m * rows + row) * outputs..][..outputs];
                for j in 0..outputs {
                    let dot: f64 = (0..inputs)
                        .map(|l| f(xr[l]) * f(w[(m * inputs + l) * outputs + j]))
                        .sum();
                    out[0].push(dot + f(b[m * outputs + j]));
                }
                for l in 0..inputs {
                    let wl = &w[(m * inputs + l) * outputs..][..outputs];
                    out[1].push((0..outputs).map(|j| f(rr[j]) * f(wl[j])).sum());
                }
            }
            for l in sampled(inputs) {
                for j in 0..outputs {
                    out[2].push(
                        (0..rows)
                            .map(|row| {
                                let q = m * rows + row;
                                f(x[q * inputs + l]) * f(r[q * outputs + j])
                            })
                            .sum(),
                    );
                }
            }
            for j in 0..outputs {
                out[3].push(
                    (0..rows)
                        .map(|row| f(r[(m * rows + row) * outputs + j]))
                        .sum(),
                );
            }
        }
        out
    }

    /// An implementation's `y`, `∂L/∂x`, `∂L/∂W`, `∂L/∂b` at [`Self::exact`]'s positions.
    fn sampled(&self, [y, dx, dw, db]: [Vec<f64>; 4]) -> [Vec<f64>; 4] {
        let [e, rows, inputs, outputs] = self.shape;
        let rows_of = |v: &[f64], n: usize, width: usize| -> Vec<f64> {
            (0..e)
                .flat_map(|m| sampled(n).map(move |row| (m, row)))
                .flat_map(|(m, row)| v[(m * n + row) * width..][..width].to_vec())
                .collect()
        };
        [
            rows_of(&y, rows, outputs),
            rows_of(&dx, rows, inputs),
            rows_of(&dw, inputs, outputs),
            db,
        ]
    }
}

fn sampled(n: usize) -> impl Iterator<Item = usize> {
    (0..n).step_by((n / SAMPLES).max(1))
}

/// `y` and the three gradients of `dense` on `device` (an autodiff device).
fn pass(dense: DenseFn, inputs: &[Tensor<3>; 4], precision: Precision) -> [Tensor<3>; 4] {
    let [x, w, b, weights] = inputs.clone().map(|t| t.require_grad());
    let y = dense(x.clone(), w.clone(), b.clone(), precision);
    let grads = (y.clone() * weights.detach()).sum().backward();
    let grad = |t: &Tensor<3>| t.grad(&grads).expect("a tracked input has a gradient");
    [y.inner(), grad(&x), grad(&w), grad(&b)]
}

fn values(t: Tensor<3>) -> Vec<f64> {
    t.into_data()
        .convert::<f64>()
        .try_into_vec()
        .expect("f64 values")
}

/// Each of `candidates`' errors against the f64 arithmetic at `[members, rows, inputs,
/// outputs]` on `device`, and its time over `reps` forward and backward passes after
/// `warmup` untimed ones.
pub fn errors(
    candidates: &[DenseFn],
    shape: [usize; 4],
    precision: Precision,
    warmup: usize,
    reps: usize,
    device: &Device,
) -> Result<Vec<Errors>, String> {
    let device = device.clone().autodiff();
    let draws = Draws::new(shape);
    let exact = draws.exact();
    let inputs = draws.tensors(&device);
    let sync = || device.sync().map_err(|e| format!("device: {e:?}"));
    let mut out = vec![];
    for &dense in candidates {
        let got = draws.sampled(pass(dense, &inputs, precision).map(values));
        let mut relative = [0.0; 4];
        for (q, (g, x)) in got.iter().zip(&exact).enumerate() {
            if g.len() != x.len() {
                return Err(format!(
                    "{}: {} values against {}",
                    QUANTITIES[q],
                    g.len(),
                    x.len()
                ));
            }
            // `f64::max` would pass over a NaN: every value must be finite.
            if g.iter().any(|v| !v.is_finite()) {
                return Err(format!("{}: non-finite values", QUANTITIES[q]));
            }
            let largest = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = g
                .iter()
                .zip(x)
                .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
            relative[q] = worst / largest.max(f64::MIN_POSITIVE);
        }
        for _ in 0..warmup {
            drop(pass(dense, &inputs, precision));
        }
        sync()?;
        let start = Instant::now();
        for _ in 0..reps {
            drop(pass(dense, &inputs, precision));
        }
        sync()?;
        let seconds = start.elapsed().as_secs_f64() / reps.max(1) as f64;
        out.push(Errors { relative, seconds });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On flex both implementations are within f32 rounding of the exact arithmetic, and
    /// a layer whose bias gradient is wrong (the bias counted twice) is caught there and
    /// only there.
    #[test]
    fn the_errors_are_rounding_and_a_wrong_gradient_is_seen() {
        fn doubled(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>, p: Precision) -> Tensor<3> {
            let y = super::super::composed(x, w, b.clone(), p);
            y + (b.clone() - b.detach())
        }
        let device = Device::flex();
        let shape = [2, 40, 24, 8];
        let e = errors(
            &[super::super::composed, super::super::fused, doubled],
            shape,
            Precision::F32,
            0,
            1,
            &device,
        )
        .unwrap();
        for ok in &e[..2] {
            assert!(ok.relative.iter().all(|r| *r < 1e-5), "{e:?}");
            assert!(ok.seconds > 0.0);
        }
        // `b − b.detach()` is 0 with gradient 1: the bias gradient doubles, nothing else.
        let wrong = &e[2].relative;
        assert!(wrong[..3].iter().all(|r| *r < 1e-5), "{e:?}");
        assert!((wrong[3] - 1.0).abs() < 1e-5, "{e:?}");
        let bf16 = errors(
            &[super::super::fused],
            shape,
            Precision::Bf16,
            0,
            1,
            &device,
        )
        .unwrap();
        assert!(bf16[0].relative.iter().all(|r| *r < 2e-2), "{bf16:?}");
        assert!(bf16[0].relative[0] > 1e-4, "bf16 rounds: {bf16:?}");
    }
}
