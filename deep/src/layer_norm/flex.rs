//! The fused LayerNorm on burn's flex (CPU) backend, **bit for bit** the composed form of
//! [`super::composed`] (and [`super::composed_relu`]) with burn's autodiff: the same `f32`
//! operations on every element in the same order, and every sum (the row means, the
//! variance's gradient, the column sums) computed by flex's own `sum_dim`/`mean_dim`, so the
//! SIMD summation order is flex's. What it removes is the composed form's ~10 tensor passes
//! forward and ~25 backward per LayerNorm, each allocating its output and recording an
//! autodiff node: at the pendulum preset the LayerNorms were about half of the update's time
//! (BENCHMARKS.md, "The CPU levers, one by one").
//!
//! The composed backward pass, as burn 0.22's autodiff runs it (nodes deepest first), with
//! `c = x − μ`, `s = √(σ² + ε)`, `n = c/s`, `d` = `∂L/∂y` (masked by the ReLU when there is
//! one), `W` the row's width:
//! - `y = n·γ + β`: `∂L/∂β = Σ_rows d`, `∂L/∂γ = Σ_rows d·n`, `∂L/∂n = d·γ`;
//! - `n = c/s`: `∂L/∂c ← (d·γ)·(1/s)` first; `∂L/∂s = Σ_row (d·γ)·((−c)/(s·s))`;
//! - `s = √v`: `∂L/∂v = ∂L/∂s · (v^(−1/2)/2)` (`powf`, as burn's `sqrt` backward);
//! - `σ² = mean(c·c)`: `∂L/∂(c·c) = (1/W)·∂L/∂v`, and `c·c`'s two operands each add
//!   `∂L/∂(c·c)·c` to `∂L/∂c` (burn's `square` is `c·c`): `∂L/∂c = b + (b + a)`;
//! - `c = x − μ`: `∂L/∂x = ∂L/∂c + (1/W)·Σ_row(−∂L/∂c)` (the mean's path).
//!
//! The tests check forward and gradients against the composed form bit for bit.

use super::autodiff::{FusedLayerNorm, NormKernels};
use burn::backend::Flex;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::tensor::{Shape, TensorData};
use burn_backend::TensorMetadata;
use burn_backend::ops::FloatTensorOps;

/// `t` as a contiguous `f32` buffer that covers its whole storage (copied only if not).
fn contiguous(t: FlexTensor) -> FlexTensor {
    t.to_contiguous()
}

/// A new contiguous tensor of `shape` holding `values`.
fn tensor(values: Vec<f32>, shape: [usize; 3]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// `t`'s values (contiguous: see [`contiguous`]).
fn values(t: &FlexTensor) -> &[f32] {
    t.storage::<f32>()
}

/// `[E, B, W]` of `t`.
fn dims(t: &FlexTensor) -> [usize; 3] {
    t.shape().dims::<3>()
}

/// The row statistics are `μ`, `s = √(σ² + ε)` and `σ² + ε` (burn's `sqrt` backward reads
/// its input), `[E, B, 1]` each: the composed form's own intermediate tensors.
impl NormKernels for Flex {
    type Stats = (FlexTensor, FlexTensor, FlexTensor);

    fn rows(t: FlexTensor) -> FlexTensor {
        contiguous(t)
    }

    fn norm_forward(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f32,
        relu: bool,
    ) -> (FlexTensor, Self::Stats) {
        let (x, gamma, beta) = (contiguous(x), contiguous(gamma), contiguous(beta));
        let [e, b, w] = dims(&x);
        let mean = Flex::float_mean_dim(x.clone(), 2);
        let (xs, ms) = (values(&x), values(&mean));
        let mut squares = vec![0.0f32; e * b * w];
        for ((row, out), &m) in xs.chunks_exact(w).zip(squares.chunks_exact_mut(w)).zip(ms) {
            // Slices of one length, so that the loop is vectorised without bounds checks.
            let (row, out) = (&row[..w], &mut out[..w]);
            for i in 0..w {
                let c = row[i] - m;
                out[i] = c * c;
            }
        }
        let var = Flex::float_mean_dim(tensor(squares, [e, b, w]), 2);
        // The scalar as the composed `add_scalar(ε)` passes it (f64, rounded to f32 by flex).
        let var_eps = Flex::float_add_scalar(var, f64::from(epsilon).into());
        let sd = Flex::float_sqrt(var_eps.clone());
        let (ss, gs, bs) = (values(&sd), values(&gamma), values(&beta));
        let mut y = vec![0.0f32; e * b * w];
        for (r, (row, out)) in xs.chunks_exact(w).zip(y.chunks_exact_mut(w)).enumerate() {
            let member = r / b;
            let (g, bt) = (&gs[member * w..][..w], &bs[member * w..][..w]);
            let (row, out) = (&row[..w], &mut out[..w]);
            let (m, s) = (ms[r], ss[r]);
            for i in 0..w {
                out[i] = (row[i] - m) / s * g[i] + bt[i];
            }
            if relu {
                // flex's `relu`: NaN passes.
                for v in out.iter_mut() {
                    *v = if v.is_nan() || *v > 0.0 { *v } else { 0.0 };
                }
            }
        }
        (tensor(y, [e, b, w]), (mean, sd, var_eps))
    }

    fn norm_backward(
        x: FlexTensor,
        gamma: FlexTensor,
        (mean, sd, var_eps): Self::Stats,
        dy: FlexTensor,
        relu_output: Option<FlexTensor>,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, gamma, dy) = (contiguous(x), contiguous(gamma), contiguous(dy));
        let relu_output = relu_output.map(contiguous);
        let [e, b, w] = dims(&x);
        let len = e * b * w;
        let (xs, ms, ss, gs) = (values(&x), values(&mean), values(&sd), values(&gamma));
        let dys = values(&dy);
        // Pass 1: the ReLU's mask, `d·n` (for ∂L/∂γ), `d·γ` and its term of ∂L/∂s.
        let mut masked = relu_output.as_ref().map(|y| {
            // flex's `relu_backward`: the gradient passes where the output is > 0 or NaN.
            let ys = values(y);
            ys.iter()
                .zip(dys)
                .map(|(&out, &d)| if out.is_nan() || out > 0.0 { d } else { 0.0 })
                .collect::<Vec<f32>>()
        });
        let ds: &[f32] = masked.as_deref().unwrap_or(dys);
        let mut d_n = vec![0.0f32; len];
        let mut d_gamma_n = vec![0.0f32; len];
        let mut s_terms = vec![0.0f32; len];
        for r in 0..e * b {
            let g = &gs[(r / b) * w..][..w];
            let (m, s) = (ms[r], ss[r]);
            let s2 = s * s;
            let row = r * w..(r + 1) * w;
            let (xr, dr) = (&xs[row.clone()][..w], &ds[row.clone()][..w]);
            let nr = &mut d_n[row.clone()][..w];
            let gr = &mut d_gamma_n[row.clone()][..w];
            let sr = &mut s_terms[row][..w];
            for i in 0..w {
                let c = xr[i] - m;
                let d = dr[i];
                nr[i] = d * (c / s);
                let dg = d * g[i];
                gr[i] = dg;
                sr[i] = dg * (-c / s2);
            }
        }
        let d_sd = values(&Flex::float_sum_dim(tensor(s_terms, [e, b, w]), 2)).to_vec();
        let inv_w = (1.0 / w as f64) as f32;
        let ves = values(&var_eps);
        // ∂L/∂σ² per row, through burn's `mean_dim` backward (a sum over its size-1 axis).
        let d_var: Vec<f32> = d_sd
            .iter()
            .zip(ves)
            .map(|(&g, &v)| g * (v.powf(-0.5) / 2.0))
            .collect();
        let d_var = Flex::float_sum_dim(tensor(d_var, [e, b, 1]), 2);
        let dvs = values(&d_var);
        // Pass 2: ∂L/∂c, and its negation for the mean's sum.
        let mut dx = d_gamma_n;
        let mut neg = vec![0.0f32; len];
        for r in 0..e * b {
            let (m, rs, q) = (ms[r], 1.0 / ss[r], inv_w * dvs[r]);
            let row = r * w..(r + 1) * w;
            let xr = &xs[row.clone()][..w];
            let (dr, nr) = (&mut dx[row.clone()][..w], &mut neg[row][..w]);
            for i in 0..w {
                let a = dr[i] * rs;
                let bb = q * (xr[i] - m);
                let dc = bb + (bb + a);
                dr[i] = dc;
                nr[i] = -dc;
            }
        }
        let d_mean = Flex::float_sum_dim(tensor(neg, [e, b, w]), 2);
        let d_mean = Flex::float_sum_dim(d_mean, 2);
        let dms = values(&d_mean);
        // Pass 3: the mean's path.
        for (r, row) in dx.chunks_exact_mut(w).enumerate() {
            let q = inv_w * dms[r];
            for v in row {
                *v += q;
            }
        }
        let d_beta = match masked.take() {
            Some(masked) => tensor(masked, [e, b, w]),
            None => dy,
        };
        let shape = Shape::new([e, b, w]);
        debug_assert_eq!(d_beta.shape(), shape);
        (tensor(dx, [e, b, w]), tensor(d_n, [e, b, w]), d_beta)
    }
}

impl FusedLayerNorm for Flex {
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
        relu: bool,
    ) -> FloatTensor<Self> {
        Self::norm_forward(x, gamma, beta, epsilon, relu).0
    }
}

#[cfg(test)]
mod tests {
    use super::super::{composed, composed_relu, fused, fused_relu};
    use crate::backend::Device;
    use burn::tensor::{Tensor, TensorData};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    type Norm = fn(Tensor<3>, Tensor<3>, Tensor<3>, f64) -> Tensor<3>;

    fn bits(t: Tensor<3>) -> Vec<u32> {
        let v: Vec<f32> = t.into_data().try_into_vec().expect("f32 values");
        v.into_iter().map(f32::to_bits).collect()
    }

    /// `x` `[E, B, W]` with rows of different offsets and scales, one constant row (zero
    /// variance: `s = √ε`) and, in it, pre-activations that are exactly zero where `β` is
    /// (the ReLU's kink); `γ`, `β` `[E, 1, W]`; loss weights `[E, B, W]`.
    fn draws(e: usize, b: usize, w: usize, seed: u64) -> [Vec<f32>; 4] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut u =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
        let shifts = u(e * b);
        let mut x: Vec<f32> = u(e * b * w)
            .iter()
            .enumerate()
            .map(|(i, v)| 3.0 * shifts[i / w] + (1.5 + shifts[i / w]) * v)
            .collect();
        x[..w].fill(0.75);
        let gamma = u(e * w).iter().map(|v| 1.0 + 0.5 * v).collect();
        let mut beta = u(e * w);
        beta[0] = 0.0;
        (w > 3).then(|| beta[3] = 0.0);
        [x, gamma, beta, u(e * b * w)]
    }

    /// `(y, ∂L/∂x, ∂L/∂γ, ∂L/∂β)` of `norm` for `L = Σ y ⊙ R` (and, with `twice`, `y`
    /// feeding a second term too, as a residual sum does) on flex's autodiff device.
    fn pass(norm: Norm, d: &[Vec<f32>; 4], [e, b, w]: [usize; 3], twice: bool) -> [Vec<u32>; 4] {
        let device = Device::flex().autodiff();
        let t = |v: &Vec<f32>, s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.clone(), s), &device)
        };
        let x = t(&d[0], [e, b, w]).require_grad();
        let gamma = t(&d[1], [e, 1, w]).require_grad();
        let beta = t(&d[2], [e, 1, w]).require_grad();
        let weights = t(&d[3], [e, b, w]);
        let y = norm(
            x.clone(),
            gamma.clone(),
            beta.clone(),
            crate::nets::LayerNorm::EPSILON,
        );
        let mut loss = (y.clone() * weights).sum();
        if twice {
            loss = loss + (y.clone() * y.clone()).sum();
        }
        let grads = loss.backward();
        let g = |t: &Tensor<3>| t.grad(&grads).expect("a tracked input has a gradient");
        [
            bits(y.inner()),
            bits(g(&x)),
            bits(g(&gamma)),
            bits(g(&beta)),
        ]
    }

    /// Forward values and every gradient equal the composed form's to the bit, with and
    /// without the ReLU, at widths below, at and off flex's SIMD lanes, one row a member
    /// (no batch axis to sum over) and several members.
    #[test]
    fn fused_equals_composed_bit_for_bit() {
        let shapes = [
            [2, 5, 7],
            [1, 3, 64],
            [3, 17, 100],
            [2, 1, 33],
            [2, 128, 64],
        ];
        for (k, shape) in shapes.into_iter().enumerate() {
            let d = draws(shape[0], shape[1], shape[2], k as u64);
            for twice in [false, true] {
                for (reference, candidate, name) in [
                    (composed as Norm, fused as Norm, "LN"),
                    (composed_relu as Norm, fused_relu as Norm, "ReLU(LN)"),
                ] {
                    let a = pass(reference, &d, shape, twice);
                    let b = pass(candidate, &d, shape, twice);
                    for (q, (u, v)) in ["y", "dx", "dgamma", "dbeta"].iter().zip(a.iter().zip(&b)) {
                        assert!(u == v, "{name} {shape:?} twice={twice}: {q} differs");
                    }
                }
            }
        }
    }

    /// The check above can fail: a LayerNorm that differs by one rounding (`x̂` as
    /// `(x − μ)·(1/s)`) is told apart.
    #[test]
    fn a_one_rounding_difference_is_seen() {
        fn other(x: Tensor<3>, g: Tensor<3>, b: Tensor<3>, eps: f64) -> Tensor<3> {
            let mean = x.clone().mean_dim(2);
            let centred = x - mean;
            let var = centred.clone().square().mean_dim(2);
            (centred * var.add_scalar(eps).sqrt().recip()) * g + b
        }
        let shape = [2, 16, 64];
        let d = draws(2, 16, 64, 9);
        let a = pass(composed, &d, shape, false);
        let b = pass(other, &d, shape, false);
        assert!(a[0] != b[0] && a[1] != b[1]);
    }

    /// Without autodiff tracking (the target critics, acting) the forward pass is the
    /// composed one's too.
    #[test]
    fn the_untracked_forward_equals_composed() {
        let (shape, d) = ([2, 9, 40], draws(2, 9, 40, 3));
        let device = Device::flex();
        let t = |v: &Vec<f32>, s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.clone(), s), &device)
        };
        let args = || (t(&d[0], shape), t(&d[1], [2, 1, 40]), t(&d[2], [2, 1, 40]));
        for (reference, candidate) in [
            (composed as Norm, fused as Norm),
            (composed_relu, fused_relu),
        ] {
            let (x, g, b) = args();
            let a = bits(reference(x, g, b, 1e-5));
            let (x, g, b) = args();
            assert_eq!(a, bits(candidate(x, g, b, 1e-5)));
        }
    }
}
