//! The same three products through cuBLASLt (NVIDIA's matrix-product library, through
//! cudarc), on a stream of its own and replayed from a CUDA graph, as an update graph
//! would hold them: the rate a dense layer could reach with cuBLAS-class kernels, measured
//! beside burn-cuda's own products (`bench matmul --backend cuda`) and PyTorch's.
//!
//! Every buffer, the cuBLASLt workspace included, is allocated before the recording (with
//! no workspace cuBLAS ≥ 12.2 allocates inside the call, which a graph recording cannot
//! hold), and each product's algorithm is picked once by cuBLASLt's heuristic while
//! recording (no autotuning). Row-major `C = A·B` is the column-major `Cᵀ = Bᵀ·Aᵀ`, so
//! each product is issued with its operands swapped (cuBLAS is column-major).

use crate::nets::Precision;
use burn::tensor::bf16;
use cudarc::cublaslt::{CudaBlasLT, Matmul, MatmulConfig};
use cudarc::driver::sys::{CUgraphInstantiate_flags, CUstreamCaptureMode};
use cudarc::driver::{CudaContext, CudaSlice, CudaStream, DeviceRepr, ValidAsZeroBits};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::time::Instant;

/// What [`time_products`] measured: seconds per product (forward, input gradient, weight
/// gradient) and each product's largest error against an `f64` product of the same
/// operands on the host, relative to the largest |entry| of that product (sampled rows).
pub struct Measured {
    pub seconds: [f64; 3],
    pub relative_error: [f64; 3],
}

/// Row-major `[m, k]·[k, n]` with either operand stored transposed (`lhs_t`: `A` is held
/// as `[k, m]`; `rhs_t`: `B` as `[n, k]`).
#[derive(Clone, Copy)]
struct Product {
    m: usize,
    k: usize,
    n: usize,
    lhs_t: bool,
    rhs_t: bool,
}

impl Product {
    /// The three products of a `rows × width` input and a `width × width` weight, in
    /// [`super::time_products`]'s order: `X·W`, `dY·Wᵀ` (W held `[in, out]`), `Xᵀ·dY`.
    fn of_layer(rows: usize, width: usize) -> [Self; 3] {
        let p = |m, k, n, lhs_t, rhs_t| Product {
            m,
            k,
            n,
            lhs_t,
            rhs_t,
        };
        [
            p(rows, width, width, false, false),
            p(rows, width, width, false, true),
            p(width, rows, width, true, false),
        ]
    }

    /// The column-major call for row-major `C = A·B`: `Cᵀ (n×m) = Bᵀ·Aᵀ`, cuBLAS's `A` is
    /// our `B` and its `B` our `A`; a row-major `[r, c]` buffer is a column-major `c × r`
    /// one, so an operand stored transposed is passed with the transpose flag.
    fn config(&self, members: usize) -> MatmulConfig {
        let (m, k, n) = (self.m as i64, self.k as i64, self.n as i64);
        MatmulConfig {
            transa: self.rhs_t,
            transb: self.lhs_t,
            transc: false,
            m: n as u64,
            n: m as u64,
            k: k as u64,
            alpha: 1.0,
            lda: if self.rhs_t { k } else { n },
            ldb: if self.lhs_t { m } else { k },
            beta: 0.0,
            ldc: n,
            stride_a: Some(k * n),
            stride_b: Some(m * k),
            stride_c: Some(m * n),
            stride_bias: None,
            batch_size: (members > 1).then_some(members as i32),
        }
    }

    /// `A[i, l]` of member `e` from its row-major storage.
    fn lhs(&self, a: &[f64], e: usize, i: usize, l: usize) -> f64 {
        let base = e * self.m * self.k;
        match self.lhs_t {
            false => a[base + i * self.k + l],
            true => a[base + l * self.m + i],
        }
    }

    fn rhs(&self, b: &[f64], e: usize, l: usize, j: usize) -> f64 {
        let base = e * self.k * self.n;
        match self.rhs_t {
            false => b[base + l * self.n + j],
            true => b[base + j * self.k + l],
        }
    }
}

/// The operand type of one precision (f32 with TF32 tensor cores, as burn-cuda and
/// PyTorch's `allow_tf32`; bf16 with f32 accumulation, as `torch.autocast`).
trait Element: DeviceRepr + ValidAsZeroBits + Copy + Unpin + 'static {
    fn of(x: f32) -> Self;
    fn value(self) -> f64;
}

impl Element for f32 {
    fn of(x: f32) -> Self {
        x
    }
    fn value(self) -> f64 {
        f64::from(self)
    }
}

impl Element for bf16 {
    fn of(x: f32) -> Self {
        bf16::from_f32(x)
    }
    fn value(self) -> f64 {
        f64::from(self.to_f32())
    }
}

/// Times the three products of `members` layers of `rows × width` inputs and `width ×
/// width` weights on CUDA device 0: `warmup` untimed graph replays, then `reps` timed
/// ones, each replay `PER_GRAPH` (20) products of one shape.
pub fn time_products(
    members: usize,
    rows: usize,
    width: usize,
    precision: Precision,
    warmup: usize,
    reps: usize,
) -> Result<Measured, String> {
    let ctx = CudaContext::new(0).map_err(|e| format!("CUDA device 0: {e:?}"))?;
    // Buffers are used on one stream only: cudarc's cross-stream events would be
    // recorded into the graph for nothing.
    unsafe { ctx.disable_event_tracking() };
    let stream = ctx.new_stream().map_err(|e| format!("stream: {e:?}"))?;
    let lt = CudaBlasLT::new(stream.clone()).map_err(|e| format!("cuBLASLt: {e:?}"))?;
    let mut out = Measured {
        seconds: [0.0; 3],
        relative_error: [0.0; 3],
    };
    for (i, p) in Product::of_layer(rows, width).into_iter().enumerate() {
        let (s, err) = match precision {
            Precision::F32 => one::<f32>(&lt, &stream, p, members, warmup, reps)?,
            Precision::Bf16 => one::<bf16>(&lt, &stream, p, members, warmup, reps)?,
        };
        out.seconds[i] = s;
        out.relative_error[i] = err;
    }
    Ok(out)
}

/// Products of one shape recorded in one graph (enough that the replay's own launch is
/// amortised).
const PER_GRAPH: usize = 20;

fn one<T: Element>(
    lt: &CudaBlasLT,
    stream: &Arc<CudaStream>,
    p: Product,
    members: usize,
    warmup: usize,
    reps: usize,
) -> Result<(f64, f64), String>
where
    CudaBlasLT: Matmul<T>,
{
    let dev = |e: cudarc::driver::DriverError| format!("device: {e:?}");
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    // Operands of a dense layer's size: U(−1/√k, 1/√k), rounded to the operand type.
    let bound = 1.0 / (p.k as f32).sqrt();
    let mut draw = |len: usize| -> Vec<T> {
        (0..len)
            .map(|_| T::of(rng.random_range(-bound..bound)))
            .collect()
    };
    let (a_host, b_host) = (draw(members * p.m * p.k), draw(members * p.k * p.n));
    let a: CudaSlice<T> = stream.clone_htod(&a_host).map_err(dev)?;
    let b: CudaSlice<T> = stream.clone_htod(&b_host).map_err(dev)?;
    let mut c: CudaSlice<T> = stream.alloc_zeros(members * p.m * p.n).map_err(dev)?;
    let cfg = p.config(members);
    let blas = |e: cudarc::cublaslt::result::CublasError| format!("cuBLASLt: {e:?}");

    // Checked once outside the graph: the layout arithmetic above against f64 on the host.
    // SAFETY: the buffers hold `members` matrices of the sizes `cfg` describes.
    unsafe { lt.matmul(cfg, &b, &a, &mut c, None, None) }.map_err(blas)?;
    let c_host: Vec<T> = stream.clone_dtoh(&c).map_err(dev)?;
    let (a64, b64): (Vec<f64>, Vec<f64>) = (
        a_host.iter().map(|x| x.value()).collect(),
        b_host.iter().map(|x| x.value()).collect(),
    );
    let (mut worst, mut largest) = (0.0f64, 0.0f64);
    for e in 0..members {
        for i in (0..p.m).step_by((p.m / 16).max(1)) {
            for j in 0..p.n {
                let exact: f64 = (0..p.k)
                    .map(|l| p.lhs(&a64, e, i, l) * p.rhs(&b64, e, l, j))
                    .sum();
                let got = c_host[e * p.m * p.n + i * p.n + j].value();
                worst = worst.max((got - exact).abs());
                largest = largest.max(exact.abs());
            }
        }
    }

    stream
        .begin_capture(CUstreamCaptureMode::CU_STREAM_CAPTURE_MODE_THREAD_LOCAL)
        .map_err(dev)?;
    for _ in 0..PER_GRAPH {
        // SAFETY: as above.
        if let Err(e) = unsafe { lt.matmul(cfg, &b, &a, &mut c, None, None) } {
            let _ = stream.end_capture(CUgraphInstantiate_flags(0));
            return Err(blas(e));
        }
    }
    let graph = stream
        .end_capture(CUgraphInstantiate_flags(0))
        .map_err(dev)?
        .ok_or("the recording captured nothing")?;
    for _ in 0..warmup.max(1) {
        graph.launch().map_err(dev)?;
    }
    stream.synchronize().map_err(dev)?;
    let start = Instant::now();
    for _ in 0..reps {
        graph.launch().map_err(dev)?;
    }
    stream.synchronize().map_err(dev)?;
    let seconds = start.elapsed().as_secs_f64() / (reps.max(1) * PER_GRAPH) as f64;
    Ok((seconds, worst / largest.max(f64::MIN_POSITIVE)))
}
