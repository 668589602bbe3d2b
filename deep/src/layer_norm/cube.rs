//! The fused LayerNorm on burn's CubeCL backend: one kernel for the forward pass and one for
//! the input gradient, where the composed LayerNorm of [`super::composed`] launches about nine
//! kernels forward and more backward, and burn 0.22 (without autotune) reduces each row with a
//! single thread. Here one cube of [`BLOCK`] units normalises one row, with its two sums
//! reduced in shared memory; the gain and offset gradients are column sums over the batch,
//! both in one more kernel (`column_sums_kernel`, a fixed order).
//!
//! The backward pass is the standard one for biased variance (Ba, Kiros and Hinton, 2016):
//! with `x̂ = (x − μ)·r`, `r = 1/√(σ² + ε)` and `g = ∂L/∂y · γ`,
//! `∂L/∂x = r·(g − mean(g) − x̂·mean(g·x̂))`, `∂L/∂γ = Σ_rows ∂L/∂y·x̂`, `∂L/∂β = Σ_rows ∂L/∂y`.
//! With the networks' ReLU after the LayerNorm in the same kernels, `∂L/∂y` is first zeroed
//! where the output is `≤ 0`, as burn's `relu_backward` does: that removes the ReLU's two
//! kernels forward and two backward.

use super::autodiff::{FusedLayerNorm, NormKernels};
use burn::backend::Cube;
use burn_backend::cubecl::dtype_to_storage_type;
use burn_backend::{Shape, TensorMetadata};
use burn_cubecl::kernel::untile;
use burn_cubecl::ops::numeric::empty_device_dtype;
use burn_cubecl::tensor::CubeTensor;
use cubecl::prelude::*;

/// Units per cube (one row each): a power of two for the tree reduction. 256 covers a
/// 512-wide row in two elements a unit and a 2048-wide one in eight.
const BLOCK: u32 = 256;

/// The sum of `shared[0..CUBE_DIM]` (every unit of the cube calls it after writing its
/// own entry; `CUBE_DIM` is a power of two). The tree leaves it in `shared[0]`.
#[cube]
fn block_sum<F: Float>(shared: &mut Shared<[F]>) -> F {
    sync_cube();
    let mut s = CUBE_DIM / 2;
    while s > 0 {
        if UNIT_POS < s {
            let v = shared[(UNIT_POS + s) as usize];
            shared[UNIT_POS as usize] += v;
        }
        sync_cube();
        s /= 2;
    }
    shared[0]
}

/// One row of `x` `[E, B, W]` per cube: `y = (x − μ)/√(σ² + ε)·γ + β` with the member's `γ`,
/// `β` `[E, 1, W]` (then `ReLU(y)` if `relu`), and the row's `μ` and `r = 1/√(σ² + ε)` into
/// `mean`, `rstd` `[E, B, 1]`.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn forward_kernel<F: Float>(
    x: &Tensor<F>,
    gamma: &Tensor<F>,
    beta: &Tensor<F>,
    y: &mut Tensor<F>,
    mean: &mut Tensor<F>,
    rstd: &mut Tensor<F>,
    epsilon: f32,
    #[comptime] block: u32,
    #[comptime] relu: bool,
    #[define(F)] _dtype: ElemType,
) {
    let rows = x.shape(1);
    let width = x.shape(2);
    let row = CUBE_POS_X as usize;
    let e = row / rows;
    let b = row % rows;
    let unit = UNIT_POS_X as usize;
    let step = block as usize;
    let xo = e * x.stride(0) + b * x.stride(1);
    let yo = e * y.stride(0) + b * y.stride(1);
    let ys = y.stride(2);
    let mo = e * mean.stride(0) + b * mean.stride(1);
    let ro = e * rstd.stride(0) + b * rstd.stride(1);
    let go = e * gamma.stride(0);
    let bo = e * beta.stride(0);
    let mut shared = Shared::new_slice(block as usize);

    let mut acc = F::new(0.0_f32);
    let mut w = unit;
    while w < width {
        acc += x[xo + w * x.stride(2)];
        w += step;
    }
    shared[unit] = acc;
    let mu = block_sum::<F>(&mut shared) / F::cast_from(width as u32);
    sync_cube();

    let mut sq = F::new(0.0_f32);
    let mut w = unit;
    while w < width {
        let c = x[xo + w * x.stride(2)] - mu;
        sq += c * c;
        w += step;
    }
    shared[unit] = sq;
    let var = block_sum::<F>(&mut shared) / F::cast_from(width as u32);
    let sd = (var + F::cast_from(epsilon)).sqrt();

    let mut w = unit;
    while w < width {
        let c = x[xo + w * x.stride(2)] - mu;
        let v = c / sd * gamma[go + w * gamma.stride(2)] + beta[bo + w * beta.stride(2)];
        // burn's ReLU: `mask_fill(v <= 0, 0)`, so a NaN passes as it does there.
        if relu {
            y[yo + w * ys] = select(v <= F::new(0.0_f32), F::new(0.0_f32), v);
        } else {
            y[yo + w * ys] = v;
        }
        w += step;
    }
    if unit == 0 {
        mean[mo] = mu;
        rstd[ro] = F::new(1.0_f32) / sd;
    }
}

/// One row per cube: the input gradient `dx` and `dy·x̂` (whose column sums are `∂L/∂γ`).
/// With `relu`, `dy` is first masked where the forward output `y` is `≤ 0` (burn's
/// `relu_backward`), and the masked `dy` (whose column sums are `∂L/∂β`) goes to `dy_relu`;
/// without it, `y` and `dy_relu` are not read or written.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn backward_kernel<F: Float>(
    x: &Tensor<F>,
    gamma: &Tensor<F>,
    mean: &Tensor<F>,
    rstd: &Tensor<F>,
    dy: &Tensor<F>,
    y: &Tensor<F>,
    dx: &mut Tensor<F>,
    dy_xhat: &mut Tensor<F>,
    dy_relu: &mut Tensor<F>,
    #[comptime] block: u32,
    #[comptime] relu: bool,
    #[define(F)] _dtype: ElemType,
) {
    let rows = x.shape(1);
    let width = x.shape(2);
    let row = CUBE_POS_X as usize;
    let e = row / rows;
    let b = row % rows;
    let unit = UNIT_POS_X as usize;
    let step = block as usize;
    let xo = e * x.stride(0) + b * x.stride(1);
    let dyo = e * dy.stride(0) + b * dy.stride(1);
    let yo = e * y.stride(0) + b * y.stride(1);
    let dro = e * dy_relu.stride(0) + b * dy_relu.stride(1);
    let drs = dy_relu.stride(2);
    let dxo = e * dx.stride(0) + b * dx.stride(1);
    let dxs = dx.stride(2);
    let to = e * dy_xhat.stride(0) + b * dy_xhat.stride(1);
    let ts = dy_xhat.stride(2);
    let go = e * gamma.stride(0);
    let mu = mean[e * mean.stride(0) + b * mean.stride(1)];
    let r = rstd[e * rstd.stride(0) + b * rstd.stride(1)];
    let mut sum_g = Shared::new_slice(block as usize);
    let mut sum_gx = Shared::new_slice(block as usize);

    let mut a = F::new(0.0_f32);
    let mut c = F::new(0.0_f32);
    let mut w = unit;
    while w < width {
        let xhat = (x[xo + w * x.stride(2)] - mu) * r;
        let d = masked_gradient::<F>(dy, dyo + w * dy.stride(2), y, yo + w * y.stride(2), relu);
        if relu {
            dy_relu[dro + w * drs] = d;
        }
        let g = d * gamma[go + w * gamma.stride(2)];
        a += g;
        c += g * xhat;
        dy_xhat[to + w * ts] = d * xhat;
        w += step;
    }
    sum_g[unit] = a;
    sum_gx[unit] = c;
    let n = F::cast_from(width as u32);
    let mean_g = block_sum::<F>(&mut sum_g) / n;
    let mean_gx = block_sum::<F>(&mut sum_gx) / n;

    let mut w = unit;
    while w < width {
        let xhat = (x[xo + w * x.stride(2)] - mu) * r;
        let d = masked_gradient::<F>(dy, dyo + w * dy.stride(2), y, yo + w * y.stride(2), relu);
        let g = d * gamma[go + w * gamma.stride(2)];
        dx[dxo + w * dxs] = r * (g - mean_g - xhat * mean_gx);
        w += step;
    }
}

/// The column sums `Σ_rows` of `a` and `b` `[E, B, W]` into `sa`, `sb` `[E, 1, W]` in one
/// pass: one cube of 32 × `groups` units per member and 32 columns; each unit sums every
/// `groups`-th row of its column, then the cube adds the groups in a tree over shared
/// memory. The order is fixed, so the sums are the same from run to run (burn's
/// one-pass `sum_dim` runs one thread per column, its two-stage form four kernels for two
/// sums).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn column_sums_kernel<F: Float>(
    a: &Tensor<F>,
    b: &Tensor<F>,
    sa: &mut Tensor<F>,
    sb: &mut Tensor<F>,
    #[comptime] groups: u32,
    #[define(F)] _dtype: ElemType,
) {
    let rows = a.shape(1);
    let width = a.shape(2);
    let e = CUBE_POS_Y as usize;
    let x = UNIT_POS_X as usize;
    let g = UNIT_POS_Y as usize;
    let col = CUBE_POS_X as usize * 32 + x;
    let mut shared_a = Shared::new_slice((32 * groups) as usize);
    let mut shared_b = Shared::new_slice((32 * groups) as usize);
    let mut acc_a = F::new(0.0_f32);
    let mut acc_b = F::new(0.0_f32);
    if col < width {
        let mut r = g;
        while r < rows {
            acc_a += a[e * a.stride(0) + r * a.stride(1) + col * a.stride(2)];
            acc_b += b[e * b.stride(0) + r * b.stride(1) + col * b.stride(2)];
            r += CUBE_DIM_Y as usize;
        }
    }
    shared_a[g * 32 + x] = acc_a;
    shared_b[g * 32 + x] = acc_b;
    // The tree over the row groups, as `block_sum` runs its own (runtime bounds, every
    // shared value loaded into a variable before it is used).
    sync_cube();
    let mut s = CUBE_DIM_Y / 2;
    while s > 0 {
        if UNIT_POS_Y < s {
            let va = shared_a[((UNIT_POS_Y + s) * 32 + UNIT_POS_X) as usize];
            let vb = shared_b[((UNIT_POS_Y + s) * 32 + UNIT_POS_X) as usize];
            shared_a[g * 32 + x] += va;
            shared_b[g * 32 + x] += vb;
        }
        sync_cube();
        s /= 2;
    }
    if g == 0 && col < width {
        let ia = e * sa.stride(0) + col * sa.stride(2);
        let ib = e * sb.stride(0) + col * sb.stride(2);
        let va = shared_a[x];
        let vb = shared_b[x];
        sa[ia] = va;
        sb[ib] = vb;
    }
}

/// `dy[i]`, or with `relu` zero where `y[j] ≤ 0`.
#[cube]
fn masked_gradient<F: Float>(
    dy: &Tensor<F>,
    i: usize,
    y: &Tensor<F>,
    j: usize,
    #[comptime] relu: bool,
) -> F {
    let d = dy[i];
    if relu {
        select(y[j] <= F::new(0.0_f32), F::new(0.0_f32), d)
    } else {
        d
    }
}

/// A new `[E, B, W]` (or `[E, B, 1]`) tensor on `like`'s device, of its dtype.
fn empty_like(like: &CubeTensor, shape: Shape) -> CubeTensor {
    empty_device_dtype(like.client.clone(), like.device.clone(), shape, like.dtype)
}

/// The row statistics are `μ` and `r = 1/√(σ² + ε)`, `[E, B, 1]` each.
impl NormKernels for Cube {
    type Stats = (CubeTensor, CubeTensor);

    fn rows(t: CubeTensor) -> CubeTensor {
        untile(t)
    }

    fn column_sum(t: CubeTensor) -> CubeTensor {
        super::autodiff::two_stage_column_sum::<Self>(t)
    }

    fn column_sums(a: CubeTensor, b: CubeTensor) -> (CubeTensor, CubeTensor) {
        let (a, b) = (untile(a), untile(b));
        let [e, rows, w] = a.shape().dims::<3>();
        assert_eq!(b.shape().dims::<3>(), [e, rows, w], "two sums of one shape");
        let sa = empty_like(&a, Shape::new([e, 1, w]));
        let sb = empty_like(&a, Shape::new([e, 1, w]));
        // More row groups for long batches (MT80's 4096 rows: 128 rows a unit).
        let groups: u32 = if rows >= 1024 { 32 } else { 8 };
        let dtype = dtype_to_storage_type(a.dtype);
        let client = a.client.clone();
        column_sums_kernel::launch(
            &client,
            CubeCount::Static(w.div_ceil(32) as u32, e as u32, 1),
            CubeDim::new_2d(32, groups),
            a.into_tensor_arg(),
            b.into_tensor_arg(),
            sa.clone().into_tensor_arg(),
            sb.clone().into_tensor_arg(),
            groups,
            dtype,
        );
        (sa, sb)
    }

    fn norm_forward(
        x: CubeTensor,
        gamma: CubeTensor,
        beta: CubeTensor,
        epsilon: f32,
        relu: bool,
    ) -> (CubeTensor, Self::Stats) {
        // The kernels read rows: a tensor stored in a matmul's tiles is laid out again.
        let (x, gamma, beta) = (untile(x), untile(gamma), untile(beta));
        let [e, b, w] = x.shape().dims::<3>();
        let y = empty_like(&x, Shape::new([e, b, w]));
        let mean = empty_like(&x, Shape::new([e, b, 1]));
        let rstd = empty_like(&x, Shape::new([e, b, 1]));
        let dtype = dtype_to_storage_type(x.dtype);
        let client = x.client.clone();
        forward_kernel::launch(
            &client,
            CubeCount::Static((e * b) as u32, 1, 1),
            CubeDim::new_1d(BLOCK),
            x.into_tensor_arg(),
            gamma.into_tensor_arg(),
            beta.into_tensor_arg(),
            y.clone().into_tensor_arg(),
            mean.clone().into_tensor_arg(),
            rstd.clone().into_tensor_arg(),
            epsilon,
            BLOCK,
            relu,
            dtype,
        );
        (y, (mean, rstd))
    }

    fn norm_backward(
        x: CubeTensor,
        gamma: CubeTensor,
        (mean, rstd): Self::Stats,
        dy: CubeTensor,
        relu_output: Option<CubeTensor>,
    ) -> (CubeTensor, CubeTensor, CubeTensor) {
        let (x, gamma, dy) = (untile(x), untile(gamma), untile(dy));
        let [e, b, w] = x.shape().dims::<3>();
        let dx = empty_like(&x, Shape::new([e, b, w]));
        let dy_xhat = empty_like(&x, Shape::new([e, b, w]));
        let relu = relu_output.is_some();
        // Without the ReLU the kernel neither reads `y` nor writes the masked gradient
        // (compiled out): `dy` stands in for the one, a one-element buffer for the other.
        let (y, dy_relu) = match relu_output {
            Some(y) => (untile(y), empty_like(&x, Shape::new([e, b, w]))),
            None => (dy.clone(), empty_like(&x, Shape::new([1, 1, 1]))),
        };
        let dtype = dtype_to_storage_type(x.dtype);
        let client = x.client.clone();
        backward_kernel::launch(
            &client,
            CubeCount::Static((e * b) as u32, 1, 1),
            CubeDim::new_1d(BLOCK),
            x.into_tensor_arg(),
            gamma.into_tensor_arg(),
            mean.into_tensor_arg(),
            rstd.into_tensor_arg(),
            dy.clone().into_tensor_arg(),
            y.into_tensor_arg(),
            dx.clone().into_tensor_arg(),
            dy_xhat.clone().into_tensor_arg(),
            dy_relu.clone().into_tensor_arg(),
            BLOCK,
            relu,
            dtype,
        );
        (dx, dy_xhat, if relu { dy_relu } else { dy })
    }
}

impl FusedLayerNorm for Cube {
    fn fused_layer_norm(
        x: CubeTensor,
        gamma: CubeTensor,
        beta: CubeTensor,
        epsilon: f32,
        relu: bool,
    ) -> CubeTensor {
        Self::norm_forward(x, gamma, beta, epsilon, relu).0
    }
}
