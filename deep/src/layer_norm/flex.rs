//! The fused LayerNorm on burn's flex (CPU) backend, **bit for bit** the composed form of
//! [`super::composed`] (and [`super::composed_relu`]) with burn's autodiff: the same `f32`
//! operations on every element in the same order, and every sum (the row means, the
//! variance's gradient, the column sums) computed by flex's own `sum_dim`/`mean_dim`, so the
//! SIMD summation order is flex's. What it removes is the composed form's ~10 tensor passes
//! forward and ~25 backward per LayerNorm, each allocating its output and recording an
//! autodiff node: at the pendulum preset the LayerNorms were about half of the update's time
//! (BENCHMARKS.md, "Lever 4").
//!
//! Bit for bit where the LayerNorm's input feeds nothing else in the graph (in the networks
//! it is a dense layer's output): `∂L/∂x` is registered once here, where the composed form
//! adds its two parts to whatever else `x` receives one at a time, which with a third
//! contribution can round differently.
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
use burn::tensor::TensorData;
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
        let len = e * b * w;
        let mean = Flex::float_mean_dim(x.clone(), 2);
        let (xs, ms) = (values(&x), values(&mean));
        let mut squares = vec![0.0f32; len];
        passes::squares(xs, ms, w, &mut squares);
        let var = Flex::float_mean_dim(tensor(squares, [e, b, w]), 2);
        // The scalar as the composed `add_scalar(ε)` passes it (f64, rounded to f32 by flex).
        let var_eps = Flex::float_add_scalar(var, f64::from(epsilon).into());
        let sd = Flex::float_sqrt(var_eps.clone());
        let (ss, gs, bs) = (values(&sd), values(&gamma), values(&beta));
        let mut y = vec![0.0f32; len];
        passes::outputs(xs, ms, ss, gs, bs, b, w, relu, &mut y);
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
        let masked = relu_output.as_ref().map(|y| {
            let mut masked = vec![0.0f32; len];
            passes::relu_mask(values(y), dys, &mut masked);
            masked
        });
        let ds: &[f32] = masked.as_deref().unwrap_or(dys);
        // `d·n` (for ∂L/∂γ), `d·γ` and its term of ∂L/∂s.
        let mut d_n = vec![0.0f32; len];
        let mut dx = vec![0.0f32; len];
        let mut s_terms = vec![0.0f32; len];
        passes::terms(xs, ds, ms, ss, gs, b, w, &mut d_n, &mut dx, &mut s_terms);
        let d_sd = Flex::float_sum_dim(tensor(s_terms, [e, b, w]), 2);
        // ∂L/∂σ² per row, through burn's `mean_dim` backward (a sum over its size-1 axis).
        let d_var: Vec<f32> = values(&d_sd)
            .iter()
            .zip(values(&var_eps))
            .map(|(&g, &v)| g * (v.powf(-0.5) / 2.0))
            .collect();
        let d_var = Flex::float_sum_dim(tensor(d_var, [e, b, 1]), 2);
        let inv_w = (1.0 / w as f64) as f32;
        // ∂L/∂c into `dx` (which held `d·γ`), and its negation for the mean's sum.
        let mut neg = vec![0.0f32; len];
        passes::centred(xs, ms, ss, values(&d_var), inv_w, w, &mut dx, &mut neg);
        let d_mean = Flex::float_sum_dim(tensor(neg, [e, b, w]), 2);
        let d_mean = Flex::float_sum_dim(d_mean, 2);
        passes::mean_path(values(&d_mean), inv_w, w, &mut dx);
        let d_beta = match masked {
            Some(masked) => tensor(masked, [e, b, w]),
            None => dy,
        };
        (tensor(dx, [e, b, w]), tensor(d_n, [e, b, w]), d_beta)
    }
}

/// The element-wise passes over rows `w` wide (row `r` of `x` `[E, B, W]` is member `r / B`'s).
/// Each is compiled for the baseline x86-64 (SSE2) and for AVX2 and AVX-512, picked at run
/// time by what the CPU has: the same IEEE operations in the same order in every lane width
/// (Rust contracts nothing into FMA), so every version gives the same bits; the wider ones
/// are faster. The row loops index slices cut to one length so they vectorise.
mod passes {
    /// The tests' choice of the widest version to run (0 baseline, 1 AVX2, 2 AVX-512, the
    /// default); every choice gives the same bits, so other tests running meanwhile see no
    /// difference.
    #[cfg(test)]
    pub static WIDEST: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(2);

    /// The widest version the dispatch may pick: AVX-512 outside the tests.
    #[allow(dead_code)]
    fn widest() -> u8 {
        #[cfg(test)]
        return WIDEST.load(std::sync::atomic::Ordering::Relaxed);
        #[cfg(not(test))]
        2
    }

    /// `fn name(args) body` as the baseline `portable` version and, on x86-64, AVX2 and
    /// AVX-512 copies of it, with the dispatch.
    macro_rules! multiversioned {
        ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
            $(#[$doc])*
            #[allow(clippy::too_many_arguments)]
            pub fn $name($($arg: $ty),*) {
                #[inline(always)]
                #[allow(clippy::too_many_arguments)]
                fn portable($($arg: $ty),*) $body
                #[cfg(target_arch = "x86_64")]
                {
                    #[target_feature(enable = "avx512f")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn avx512($($arg: $ty),*) {
                        portable($($arg),*)
                    }
                    #[target_feature(enable = "avx2")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn avx2($($arg: $ty),*) {
                        portable($($arg),*)
                    }
                    let widest = widest();
                    if widest >= 2 && std::arch::is_x86_feature_detected!("avx512f") {
                        // SAFETY: the CPU has AVX-512F (checked just above).
                        return unsafe { avx512($($arg),*) };
                    }
                    if widest >= 1 && std::arch::is_x86_feature_detected!("avx2") {
                        // SAFETY: the CPU has AVX2 (checked just above).
                        return unsafe { avx2($($arg),*) };
                    }
                }
                portable($($arg),*)
            }
        };
    }

    multiversioned! {
        /// `(x − μ)²` (the composed `centred.square()`, which burn computes as `c·c`).
        fn squares(xs: &[f32], ms: &[f32], w: usize, out: &mut [f32]) {
            for ((row, out), &m) in xs.chunks_exact(w).zip(out.chunks_exact_mut(w)).zip(ms) {
                let (row, out) = (&row[..w], &mut out[..w]);
                for i in 0..w {
                    let c = row[i] - m;
                    out[i] = c * c;
                }
            }
        }
    }

    multiversioned! {
        /// `y = ((x − μ)/s)·γ + β`, then flex's `relu` if `relu` (NaN passes).
        fn outputs(
            xs: &[f32],
            ms: &[f32],
            ss: &[f32],
            gs: &[f32],
            bs: &[f32],
            b: usize,
            w: usize,
            relu: bool,
            out: &mut [f32],
        ) {
            for (r, (row, out)) in xs.chunks_exact(w).zip(out.chunks_exact_mut(w)).enumerate() {
                let member = r / b;
                let (g, bt) = (&gs[member * w..][..w], &bs[member * w..][..w]);
                let (row, out) = (&row[..w], &mut out[..w]);
                let (m, s) = (ms[r], ss[r]);
                for i in 0..w {
                    out[i] = (row[i] - m) / s * g[i] + bt[i];
                }
                if relu {
                    for v in out.iter_mut() {
                        *v = if v.is_nan() || *v > 0.0 { *v } else { 0.0 };
                    }
                }
            }
        }
    }

    multiversioned! {
        /// flex's `relu_backward`: the gradient passes where the output is > 0 or NaN.
        fn relu_mask(ys: &[f32], dys: &[f32], out: &mut [f32]) {
            let n = out.len();
            let (ys, dys) = (&ys[..n], &dys[..n]);
            for i in 0..n {
                let y = ys[i];
                out[i] = if y.is_nan() || y > 0.0 { dys[i] } else { 0.0 };
            }
        }
    }

    multiversioned! {
        /// `d·n`, `d·γ` and `(d·γ)·((−c)/(s·s))` (the divide's gradient to `s`, before its
        /// row sum).
        fn terms(
            xs: &[f32],
            ds: &[f32],
            ms: &[f32],
            ss: &[f32],
            gs: &[f32],
            b: usize,
            w: usize,
            d_n: &mut [f32],
            d_g: &mut [f32],
            s_terms: &mut [f32],
        ) {
            for (r, (m, s)) in ms.iter().zip(ss).enumerate() {
                let g = &gs[(r / b) * w..][..w];
                let s2 = s * s;
                let row = r * w..(r + 1) * w;
                let (xr, dr) = (&xs[row.clone()][..w], &ds[row.clone()][..w]);
                let nr = &mut d_n[row.clone()][..w];
                let gr = &mut d_g[row.clone()][..w];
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
        }
    }

    multiversioned! {
        /// `∂L/∂c = b + (b + a)` in place of `dx`'s `d·γ`, with `a = (d·γ)·(1/s)` (the
        /// divide's) and `b = ((1/W)·∂L/∂σ²)·c` (each operand of `c·c`), and its negation
        /// (the subtraction's gradient to `μ`, before its row sum).
        fn centred(
            xs: &[f32],
            ms: &[f32],
            ss: &[f32],
            d_var: &[f32],
            inv_w: f32,
            w: usize,
            dx: &mut [f32],
            neg: &mut [f32],
        ) {
            for (r, ((m, s), dv)) in ms.iter().zip(ss).zip(d_var).enumerate() {
                let (rs, q) = (1.0 / s, inv_w * dv);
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
        }
    }

    multiversioned! {
        /// `∂L/∂x = ∂L/∂c + (1/W)·∂L/∂μ` (the mean's path).
        fn mean_path(d_mean: &[f32], inv_w: f32, w: usize, dx: &mut [f32]) {
            for (row, dm) in dx.chunks_exact_mut(w).zip(d_mean) {
                let q = inv_w * dm;
                for v in row {
                    *v += q;
                }
            }
        }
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

    /// Every lane width gives the same bits (on a CPU that has them; the baseline always).
    #[test]
    fn every_version_of_the_passes_gives_the_same_bits() {
        use std::sync::atomic::Ordering;
        let shape = [2, 19, 70];
        let d = draws(2, 19, 70, 5);
        let reference = pass(composed_relu, &d, shape, true);
        for widest in [0, 1, 2] {
            super::passes::WIDEST.store(widest, Ordering::Relaxed);
            let got = pass(fused_relu, &d, shape, true);
            super::passes::WIDEST.store(2, Ordering::Relaxed);
            assert!(got == reference, "version {widest} differs");
        }
    }

    /// The bit-for-bit check can fail: a LayerNorm that differs by one rounding (`x̂` as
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
