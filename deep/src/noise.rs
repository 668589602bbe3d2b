//! Gaussian noise drawn from the run's own generator (so one seed fixes a run on every
//! backend, and a checkpointed generator resumes the exact stream).

use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

/// One `N(0, 1)` draw (Box–Muller; `1 − u` keeps the logarithm finite).
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `n` `N(0, 1)` draws.
pub fn normal_values(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| standard_normal(rng) as f32).collect()
}

/// `[rows, cols]` `N(0, 1)` draws.
pub fn normal_data(rows: usize, cols: usize, rng: &mut impl Rng) -> TensorData {
    TensorData::new(normal_values(rows * cols, rng), [rows, cols])
}

/// A `[rows, cols]` tensor of `N(0, 1)` draws.
pub fn normal_tensor(rows: usize, cols: usize, rng: &mut impl Rng, device: &Device) -> Tensor<2> {
    Tensor::from_data(normal_data(rows, cols, rng), device)
}
