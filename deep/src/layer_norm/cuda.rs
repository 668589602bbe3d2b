//! The fused LayerNorm on burn-cuda: `kernels.cu` (CUDA C++, compiled by NVRTC at the first
//! launch, [`crate::raw_cuda::compile`]) on CubeCL's stream, so the kernels run in order
//! with burn's and are recorded with them in an update graph. One kernel forward; backward
//! one kernel for `∂L/∂x` that also sums the gain's and offset's gradients over its block's
//! rows, and one that adds the blocks' sums (where the batch spans several blocks). The
//! formulas are in `kernels.cu`; the sums run in a fixed order, so a replayed graph gives
//! the eager update's bits.
//!
//! Written in CUDA C++ rather than CubeCL for the warp shuffles (one warp a row: two
//! shuffle reductions where a cube-wide tree took sixteen barriers) and because the
//! in-kernel column sums need a second decomposition of the same block (a thread a
//! column); measured in BENCHMARKS.md, "The LayerNorm in CUDA C++".

use super::autodiff::{FusedLayerNorm, NormKernels};
use crate::raw_cuda::arg;
use burn::backend::Cube;
use burn_backend::{DType, Shape, TensorMetadata};
use burn_cubecl::kernel::{into_contiguous, untile};
use burn_cubecl::ops::numeric::empty_device_contiguous_dtype;
use burn_cubecl::tensor::CubeTensor;
use cudarc::driver::sys::{CUfunction, CUstream};
use std::sync::OnceLock;

/// Rows per block of the forward kernel (one warp each): `kernels.cu`'s `WARPS`.
const WARPS: usize = 8;
const THREADS: u32 = 32 * WARPS as u32;

/// The backward kernel's blocks per member above which each block takes more rows (up to
/// [`MAX_ROWS_PER_BLOCK`]): enough blocks to fill the GPU, few partial rows to add.
const BLOCKS_PER_MEMBER: usize = 256;
const MAX_ROWS_PER_BLOCK: usize = 64;

const SOURCE: &str = include_str!("kernels.cu");

struct Kernels {
    forward: CUfunction,
    backward: CUfunction,
    param_sums: CUfunction,
}

// SAFETY: function handles of a module loaded once and never unloaded; the driver API may
// launch them from any thread with their context current.
unsafe impl Send for Kernels {}
unsafe impl Sync for Kernels {}

static KERNELS: OnceLock<Result<Kernels, String>> = OnceLock::new();

fn fail(what: &str, e: impl std::fmt::Debug) -> ! {
    panic!(
        "LayerNorm kernels, {what}: {e:?} (SUCCESSRL_LAYER_NORM=composed runs burn's operations \
         instead)"
    )
}

fn kernels() -> &'static Kernels {
    let compiled = KERNELS.get_or_init(|| {
        let names =
            ["forward", "backward", "param_sums"].map(|n| format!("successrl_layer_norm_{n}"));
        let f = crate::raw_cuda::compile(SOURCE, &names.each_ref().map(String::as_str))?;
        Ok(Kernels {
            forward: f[0],
            backward: f[1],
            param_sums: f[2],
        })
    });
    match compiled {
        Ok(k) => k,
        Err(e) => fail("compiling", e),
    }
}

/// A new contiguous f32 tensor of `shape` on `like`'s device.
fn empty(like: &CubeTensor, shape: [usize; 3]) -> CubeTensor {
    empty_device_contiguous_dtype(
        like.client.clone(),
        like.device.clone(),
        Shape::new(shape),
        DType::F32,
    )
}

/// `t`'s device address (the stream is the same for every tensor of the device).
fn address(t: &CubeTensor) -> (u64, CUstream) {
    let (ptr, stream, _) = crate::raw_cuda::resource(t).unwrap_or_else(|e| fail("buffer", e));
    (ptr, stream)
}

fn u32_of(n: usize) -> u32 {
    u32::try_from(n).unwrap_or_else(|_| fail("a size of 2^32 or more", n))
}

/// Rows per backward block for `members` members of `rows` rows: [`WARPS`], doubled while
/// a member would have more than [`BLOCKS_PER_MEMBER`] blocks.
fn rows_per_block(members: usize, rows: usize) -> usize {
    let mut per = WARPS;
    while members * rows.div_ceil(per) > BLOCKS_PER_MEMBER && per < MAX_ROWS_PER_BLOCK {
        per *= 2;
    }
    per
}

/// The row statistics are `μ` and `r = 1/√(σ² + ε)`, `[E, B, 1]` each.
impl NormKernels for Cube {
    type Stats = (CubeTensor, CubeTensor);

    /// The kernels read contiguous rows: a tensor stored in a matmul's tiles, or strided,
    /// is laid out again.
    fn rows(t: CubeTensor) -> CubeTensor {
        into_contiguous(untile(t))
    }

    fn norm_forward(
        x: CubeTensor,
        gamma: CubeTensor,
        beta: CubeTensor,
        epsilon: f32,
        relu: bool,
    ) -> (CubeTensor, Self::Stats) {
        let (x, gamma, beta) = (Self::rows(x), Self::rows(gamma), Self::rows(beta));
        let [e, b, w] = x.shape().dims::<3>();
        let y = empty(&x, [e, b, w]);
        let (mean, rstd) = (empty(&x, [e, b, 1]), empty(&x, [e, b, 1]));
        let (mut xp, stream) = address(&x);
        let [mut gp, mut bp, mut yp, mut mp, mut rp] =
            [&gamma, &beta, &y, &mean, &rstd].map(|t| address(t).0);
        let (mut rows, mut total, mut width) = (u32_of(b), u32_of(e * b), u32_of(w));
        let (mut eps, mut relu) = (epsilon, i32::from(relu));
        let grid = (u32_of((e * b).div_ceil(WARPS)), 1, 1);
        let mut args = [
            arg(&mut xp),
            arg(&mut gp),
            arg(&mut bp),
            arg(&mut yp),
            arg(&mut mp),
            arg(&mut rp),
            arg(&mut rows),
            arg(&mut total),
            arg(&mut width),
            arg(&mut eps),
            arg(&mut relu),
        ];
        // SAFETY: the arguments are the kernel's, in its order; x, y [E, B, W], γ, β
        // [E, 1, W] and the statistics [E, B, 1] are live contiguous f32 buffers (the
        // tensors are held until the launch is enqueued, stream order keeps them after).
        unsafe { crate::raw_cuda::launch(kernels().forward, grid, THREADS, stream, &mut args) }
            .unwrap_or_else(|e| fail("forward launch", e));
        (y, (mean, rstd))
    }

    fn norm_backward(
        x: CubeTensor,
        gamma: CubeTensor,
        (mean, rstd): Self::Stats,
        dy: CubeTensor,
        relu_output: Option<CubeTensor>,
        params: bool,
    ) -> (CubeTensor, Option<(CubeTensor, CubeTensor)>) {
        let (x, gamma, dy) = (Self::rows(x), Self::rows(gamma), Self::rows(dy));
        let relu_output = relu_output.map(Self::rows);
        let [e, b, w] = x.shape().dims::<3>();
        let dx = empty(&x, [e, b, w]);
        let per_block = rows_per_block(e, b);
        let groups = b.div_ceil(per_block);
        // One block's partial row is already the sum; else the blocks' rows are added.
        let partials = params.then(|| [empty(&x, [e, groups, w]), empty(&x, [e, groups, w])]);
        let (mut xp, stream) = address(&x);
        let [mut gp, mut mp, mut rp, mut dyp, mut dxp] =
            [&gamma, &mean, &rstd, &dy, &dx].map(|t| address(t).0);
        // Null where the kernel does not read (`y` without the ReLU) or write (no params).
        let mut yp = relu_output.as_ref().map_or(0, |y| address(y).0);
        let (mut pg, mut pb) = partials
            .as_ref()
            .map_or((0, 0), |[g, b]| (address(g).0, address(b).0));
        let (mut rows, mut width, mut per) = (u32_of(b), u32_of(w), u32_of(per_block));
        let (mut relu, mut want) = (i32::from(relu_output.is_some()), i32::from(params));
        let mut args = [
            arg(&mut xp),
            arg(&mut gp),
            arg(&mut mp),
            arg(&mut rp),
            arg(&mut dyp),
            arg(&mut yp),
            arg(&mut dxp),
            arg(&mut pg),
            arg(&mut pb),
            arg(&mut rows),
            arg(&mut width),
            arg(&mut per),
            arg(&mut relu),
            arg(&mut want),
        ];
        let grid = (u32_of(groups), u32_of(e), 1);
        // SAFETY: the kernel's arguments in its order; x, dy, y, dx [E, B, W], γ [E, 1, W],
        // the statistics [E, B, 1] and the partial rows [E, groups, W] are live contiguous
        // f32 buffers; the null ones are not touched (`relu`, `params` false).
        unsafe { crate::raw_cuda::launch(kernels().backward, grid, THREADS, stream, &mut args) }
            .unwrap_or_else(|e| fail("backward launch", e));
        let sums = partials.map(|[g, bias]| match groups {
            1 => (g, bias),
            _ => param_sums(&g, &bias, [e, groups, w], stream),
        });
        (dx, sums)
    }
}

/// `Σ` over the blocks' partial rows `[E, groups, W]` of the gain's and the offset's
/// gradients, as `[E, 1, W]` each.
fn param_sums(
    partial_gamma: &CubeTensor,
    partial_beta: &CubeTensor,
    [e, groups, w]: [usize; 3],
    stream: CUstream,
) -> (CubeTensor, CubeTensor) {
    let (dg, db) = (
        empty(partial_gamma, [e, 1, w]),
        empty(partial_gamma, [e, 1, w]),
    );
    let [mut pg, mut pb, mut gp, mut bp] =
        [partial_gamma, partial_beta, &dg, &db].map(|t| address(t).0);
    let (mut members, mut count, mut width) = (u32_of(e), u32_of(groups), u32_of(w));
    let mut args = [
        arg(&mut pg),
        arg(&mut pb),
        arg(&mut gp),
        arg(&mut bp),
        arg(&mut members),
        arg(&mut count),
        arg(&mut width),
    ];
    let grid = (u32_of((e * w).div_ceil(THREADS as usize)), 1, 1);
    // SAFETY: the kernel's arguments in its order, over live contiguous f32 buffers of the
    // shapes given.
    unsafe { crate::raw_cuda::launch(kernels().param_sums, grid, THREADS, stream, &mut args) }
        .unwrap_or_else(|e| fail("parameter sums launch", e));
    (dg, db)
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
