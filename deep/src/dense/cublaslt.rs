//! The dense layer's products through cuBLASLt (NVIDIA's matrix-product library, through
//! cudarc) on burn-cuda, inside burn's update and its CUDA-graph recording: burn-cuda
//! 0.22's own products reach about a seventh of cuBLAS's rate at the presets' shapes
//! (BENCHMARKS.md, "cuBLASLt at the presets' shapes").
//!
//! Each product is enqueued on CubeCL's own stream ([`crate::raw_cuda`]), so it is
//! ordered with burn's kernels and recorded with them. Nothing is allocated while
//! recording: the workspace is allocated at the first product on a stream (an eager
//! update comes first, [`crate::capture`]), and each shape's algorithm is picked by
//! cuBLASLt's heuristic once, at its first product (no autotuning, so the cold start
//! stays short).
//!
//! Row-major `C = A·B` is the column-major `Cᵀ = Bᵀ·Aᵀ`, so each product is issued with
//! its operands swapped (cuBLAS is column-major); the forward pass's bias is cuBLASLt's
//! `BIAS` epilogue (a per-row vector of the column-major result: one entry per output),
//! and the bias gradient its `BGRADA` epilogue of the weight-gradient product.
//! f32 operands use TF32 tensor cores (as burn-cuda's products and PyTorch's `allow_tf32`),
//! bf16 ones accumulate in f32 and write f32 (Appendix A.2's bf16 forward pass).

use super::autodiff::{DenseKernels, FusedDense};
use burn::backend::Cube;
use burn::tensor::FloatDType;
use burn_backend::ops::FloatTensorOps;
use burn_backend::{DType, Shape, TensorMetadata};
use burn_cubecl::kernel::{into_contiguous, untile};
use burn_cubecl::ops::numeric::empty_device_contiguous_dtype;
use burn_cubecl::tensor::CubeTensor;
use cudarc::cublaslt::result as lt;
use cudarc::cublaslt::sys;
use cudarc::driver::sys::CUstream;
use std::collections::HashMap;
use std::ffi::c_void;
use std::sync::Mutex;

/// cuBLASLt's workspace per stream: 32 MiB, cuBLAS's recommendation for Hopper.
const WORKSPACE_BYTES: usize = 32 << 20;

/// The least alignment the picked algorithms may assume of every operand (CubeCL's
/// buffers start on 512-byte boundaries; a member's matrix inside one starts on
/// `rows·cols·4` or `·2` bytes).
const ALIGNMENT_BYTES: u32 = 16;

/// One product's shape: row-major `C[E, m, n] = op(A)·op(B)` over `E` members, `A` held
/// `[E, m, k]` (or `[E, k, m]` when `lhs_t`), `B` `[E, k, n]` (or `[E, n, k]`), each
/// member's matrix `*_stride` elements after the last (0: one matrix for all members).
#[derive(Clone, Copy, Debug, Hash, PartialEq, Eq)]
struct Key {
    members: usize,
    m: usize,
    k: usize,
    n: usize,
    lhs_t: bool,
    rhs_t: bool,
    lhs_stride: i64,
    rhs_stride: i64,
    bf16: bool,
    bias: Bias,
}

/// What a product does with a bias: nothing, add it to the product (the forward pass), or
/// write the bias gradient `∂L/∂b = Σ_rows ∂L/∂y`, the sum over the product's inner axis of
/// its right operand (the weight gradient `xᵀ·∂L/∂y`'s `∂L/∂y`).
#[derive(Clone, Copy, Debug, Hash, PartialEq, Eq)]
enum Bias {
    None,
    Add,
    Gradient,
}

/// A shape's cuBLASLt objects and algorithm, made once.
struct Plan {
    desc: sys::cublasLtMatmulDesc_t,
    /// cuBLAS's `A` (our `B`), `B` (our `A`), and `C = D`.
    layouts: [sys::cublasLtMatrixLayout_t; 3],
    algo: sys::cublasLtMatmulAlgo_t,
    /// Whether the bias is the epilogue's (`BIAS`, `BGRADA`); else it is added, or its
    /// gradient summed, after the product.
    bias_epilogue: bool,
}

struct Engine {
    handle: sys::cublasLtHandle_t,
    workspaces: HashMap<usize, u64>,
    plans: HashMap<Key, Plan>,
}

// SAFETY: the engine's handles are used only under the mutex below, by one thread at a
// time; cuBLASLt handles and descriptors may be used from any thread.
unsafe impl Send for Engine {}

static ENGINE: Mutex<Option<Engine>> = Mutex::new(None);

fn fail(what: &str, e: impl std::fmt::Debug) -> ! {
    panic!(
        "cuBLASLt {what}: {e:?} (SUCCESSRL_DENSE=composed runs burn-cuda's own products instead)"
    )
}

/// Sets one attribute of a cuBLASLt descriptor to `value`.
///
/// # Safety
/// `set` must be a cuBLASLt attribute setter for a live descriptor whose attribute takes a
/// `T`.
unsafe fn attribute<T>(
    set: impl FnOnce(*const c_void, usize) -> Result<(), lt::CublasError>,
    value: T,
) {
    if let Err(e) = set((&value) as *const T as *const c_void, size_of::<T>()) {
        fail("attribute", e);
    }
}

/// Sets one attribute of the product descriptor `desc` to `value`.
///
/// # Safety
/// `desc` is a live descriptor whose attribute `attr` takes a `T`.
unsafe fn desc_attribute<T>(
    desc: sys::cublasLtMatmulDesc_t,
    attr: sys::cublasLtMatmulDescAttributes_t,
    value: T,
) {
    unsafe {
        attribute(
            |v, s| lt::set_matmul_desc_attribute(desc, attr, v, s),
            value,
        )
    }
}

impl Engine {
    fn new() -> Self {
        // cubecl-cuda's context, current on this thread for the workspace allocations.
        crate::raw_cuda::make_current().unwrap_or_else(|e| fail("context", e));
        let handle = lt::create_handle().unwrap_or_else(|e| fail("handle", e));
        Self {
            handle,
            workspaces: HashMap::new(),
            plans: HashMap::new(),
        }
    }

    fn workspace(&mut self, stream: CUstream) -> u64 {
        *self.workspaces.entry(stream as usize).or_insert_with(|| {
            // SAFETY: a plain device allocation, on the primary context made current above.
            unsafe { cudarc::driver::result::malloc_sync(WORKSPACE_BYTES) }
                .unwrap_or_else(|e| fail("workspace", e))
        })
    }

    fn plan(&mut self, key: Key, dummy: u64) -> &Plan {
        let handle = self.handle;
        self.plans.entry(key).or_insert_with(|| {
            match unsafe { make_plan(handle, key, true, dummy) } {
                Ok(plan) => plan,
                // Not every type and layout has a bias epilogue: the bias is added (or its
                // gradient summed) after.
                Err(_) if key.bias != Bias::None => unsafe { make_plan(handle, key, false, dummy) }
                    .unwrap_or_else(|e| fail("algorithm", (key, e))),
                Err(e) => fail("algorithm", (key, e)),
            }
        })
    }
}

/// The cuBLASLt objects of `key` and the heuristic's fastest algorithm for them.
///
/// # Safety
/// `handle` is a live cuBLASLt handle; `dummy` a device address aligned to
/// [`ALIGNMENT_BYTES`] (a bias pointer for the heuristic; each product sets its own).
unsafe fn make_plan(
    handle: sys::cublasLtHandle_t,
    key: Key,
    bias_epilogue: bool,
    dummy: u64,
) -> Result<Plan, lt::CublasError> {
    use sys::cublasLtMatmulDescAttributes_t as D;
    use sys::cublasLtMatrixLayoutAttribute_t as L;
    use sys::cudaDataType_t::{CUDA_R_16BF, CUDA_R_32F};
    let Key {
        members,
        m,
        k,
        n,
        lhs_t,
        rhs_t,
        ..
    } = key;
    let (compute, operand) = match key.bf16 {
        true => (sys::cublasComputeType_t::CUBLAS_COMPUTE_32F, CUDA_R_16BF),
        false => (
            sys::cublasComputeType_t::CUBLAS_COMPUTE_32F_FAST_TF32,
            CUDA_R_32F,
        ),
    };
    let (m, k, n) = (m as u64, k as u64, n as u64);
    let desc = lt::create_matmul_desc(compute, CUDA_R_32F)?;
    unsafe {
        // cuBLAS's A is our B, its B our A (see the module's documentation).
        desc_attribute(desc, D::CUBLASLT_MATMUL_DESC_TRANSA, rhs_t as i32);
        desc_attribute(desc, D::CUBLASLT_MATMUL_DESC_TRANSB, lhs_t as i32);
    }
    // Column-major: a row-major [r, c] buffer is c × r with leading dimension c.
    let (a_rows, a_cols) = if rhs_t { (k, n) } else { (n, k) };
    let (b_rows, b_cols) = if lhs_t { (m, k) } else { (k, m) };
    let layouts = [
        lt::create_matrix_layout(operand, a_rows, a_cols, a_rows as i64)?,
        lt::create_matrix_layout(operand, b_rows, b_cols, b_rows as i64)?,
        lt::create_matrix_layout(CUDA_R_32F, n, m, n as i64)?,
    ];
    if members > 1 {
        let strides = [key.rhs_stride, key.lhs_stride, (m * n) as i64];
        for (layout, stride) in layouts.iter().zip(strides) {
            let set = |attr: L| {
                move |v: *const c_void, s: usize| unsafe {
                    lt::set_matrix_layout_attribute(*layout, attr, v, s)
                }
            };
            unsafe {
                attribute(set(L::CUBLASLT_MATRIX_LAYOUT_BATCH_COUNT), members as i32);
                attribute(set(L::CUBLASLT_MATRIX_LAYOUT_STRIDED_BATCH_OFFSET), stride);
            }
        }
    }
    use sys::cublasLtEpilogue_t as E;
    // cuBLAS's A is our right operand: for the weight gradient `xᵀ·∂L/∂y` that is `∂L/∂y`,
    // whose sum over the inner (batch) axis `BGRADA` writes, one entry per row of cuBLAS's
    // result (per output), as `BIAS` reads one.
    let epilogue = match (bias_epilogue, key.bias) {
        (false, _) | (_, Bias::None) => E::CUBLASLT_EPILOGUE_DEFAULT,
        (true, Bias::Add) => E::CUBLASLT_EPILOGUE_BIAS,
        (true, Bias::Gradient) => E::CUBLASLT_EPILOGUE_BGRADA,
    };
    let bias_epilogue = epilogue != E::CUBLASLT_EPILOGUE_DEFAULT;
    if bias_epilogue {
        unsafe {
            desc_attribute(desc, D::CUBLASLT_MATMUL_DESC_BIAS_POINTER, dummy);
            desc_attribute(desc, D::CUBLASLT_MATMUL_DESC_BIAS_DATA_TYPE, CUDA_R_32F);
            if members > 1 {
                desc_attribute(desc, D::CUBLASLT_MATMUL_DESC_BIAS_BATCH_STRIDE, n as i64);
            }
        }
    }
    unsafe { desc_attribute(desc, D::CUBLASLT_MATMUL_DESC_EPILOGUE, epilogue) };
    let pref = lt::create_matmul_pref()?;
    let set_pref = |attr: sys::cublasLtMatmulPreferenceAttributes_t| {
        move |v: *const c_void, s: usize| unsafe { lt::set_matmul_pref_attribute(pref, attr, v, s) }
    };
    {
        use sys::cublasLtMatmulPreferenceAttributes_t as P;
        unsafe {
            attribute(
                set_pref(P::CUBLASLT_MATMUL_PREF_MAX_WORKSPACE_BYTES),
                WORKSPACE_BYTES,
            );
            for attr in [
                P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_A_BYTES,
                P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_B_BYTES,
                P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_C_BYTES,
                P::CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_D_BYTES,
            ] {
                attribute(set_pref(attr), ALIGNMENT_BYTES);
            }
        }
    }
    let heuristic = unsafe {
        lt::get_matmul_algo_heuristic(
            handle, desc, layouts[0], layouts[1], layouts[2], layouts[2], pref,
        )
    };
    unsafe { lt::destroy_matmul_pref(pref)? };
    let heuristic = match heuristic {
        Ok(h) => h,
        Err(e) => {
            unsafe {
                lt::destroy_matmul_desc(desc)?;
                for layout in layouts {
                    lt::destroy_matrix_layout(layout)?;
                }
            }
            return Err(e);
        }
    };
    Ok(Plan {
        desc,
        layouts,
        algo: heuristic.algo,
        bias_epilogue,
    })
}

/// `t`'s device address and the stream to enqueue work on it, held while the returned
/// resource lives, checked for the alignment the algorithms assume.
fn resource(t: &CubeTensor) -> (u64, CUstream, impl Sized + use<>) {
    let (ptr, stream, r) = crate::raw_cuda::resource(t).unwrap_or_else(|e| fail("buffer", e));
    if !ptr.is_multiple_of(u64::from(ALIGNMENT_BYTES)) {
        fail(
            "buffer",
            format!("address {ptr:#x} is not {ALIGNMENT_BYTES}-byte aligned"),
        );
    }
    (ptr, stream, r)
}

/// The distance between members' matrices of `t` `[E, r, c]` if each is row-major and
/// contiguous (0: one matrix for all members, as an input broadcast over an ensemble).
fn member_stride(t: &CubeTensor) -> Option<i64> {
    let [e, r, c] = t.shape().dims::<3>();
    let s = t.meta.strides();
    let rows_ok = (c == 1 || s[2] == 1) && (r == 1 || s[1] == c);
    match (rows_ok, e == 1 || s[0] == r * c, s[0] == 0) {
        (true, true, _) => Some((r * c) as i64),
        (true, false, true) => Some(0),
        _ => None,
    }
}

/// `t` as the products read it: rows (a tensor stored in a matmul's tiles laid out
/// again), in bf16 if `bf16`, each member's matrix contiguous.
fn operand(t: CubeTensor, bf16: bool) -> CubeTensor {
    let t = untile(t);
    let t = match bf16 && t.dtype != DType::BF16 {
        true => Cube::float_cast(t, FloatDType::BF16),
        false => t,
    };
    match member_stride(&t) {
        Some(_) => t,
        None => into_contiguous(t),
    }
}

/// A product's bias operand: the bias to add, or the buffer `[E, 1, n]` for the bias
/// gradient (see [`Bias`]).
enum BiasOperand<'a> {
    None,
    Add(&'a CubeTensor),
    Gradient(&'a CubeTensor),
}

/// `op(lhs)·op(rhs)` per member (see [`Key`]) into a new f32 tensor, with the bias added or
/// its gradient written as `bias` says. Returns whether the gradient was written (the
/// epilogue's; else the caller sums it).
fn product(
    lhs: &CubeTensor,
    rhs: &CubeTensor,
    lhs_t: bool,
    rhs_t: bool,
    bias: BiasOperand,
) -> (CubeTensor, bool) {
    let ([e, r0, c0], [e1, r1, c1]) = (lhs.shape().dims::<3>(), rhs.shape().dims::<3>());
    let (m, k) = if lhs_t { (c0, r0) } else { (r0, c0) };
    let (k1, n) = if rhs_t { (c1, r1) } else { (r1, c1) };
    assert_eq!(
        (e, k),
        (e1, k1),
        "dense product: operand shapes {r0}x{c0}, {r1}x{c1}"
    );
    let stride = |t: &CubeTensor| member_stride(t).expect("operands are laid out as rows");
    let bf16 = lhs.dtype == DType::BF16;
    let key = Key {
        members: e,
        m,
        k,
        n,
        lhs_t,
        rhs_t,
        lhs_stride: stride(lhs),
        rhs_stride: stride(rhs),
        bf16,
        bias: match bias {
            BiasOperand::None => Bias::None,
            BiasOperand::Add(_) => Bias::Add,
            BiasOperand::Gradient(_) => Bias::Gradient,
        },
    };
    let bias_buffer = match bias {
        BiasOperand::None => None,
        BiasOperand::Add(b) | BiasOperand::Gradient(b) => Some(b),
    };
    let out = empty_device_contiguous_dtype(
        lhs.client.clone(),
        lhs.device.clone(),
        Shape::new([e, m, n]),
        DType::F32,
    );
    let (lhs_ptr, stream, _lhs) = resource(lhs);
    let (rhs_ptr, _, _rhs) = resource(rhs);
    let (out_ptr, _, _out) = resource(&out);
    let bias_ptr = bias_buffer.map(resource);
    let mut engine = ENGINE.lock().unwrap_or_else(|p| p.into_inner());
    let engine = engine.get_or_insert_with(Engine::new);
    let workspace = engine.workspace(stream);
    let handle = engine.handle;
    let plan = engine.plan(key, workspace);
    let (alpha, beta) = (1.0f32, 0.0f32);
    unsafe {
        if let (true, Some((ptr, _, _))) = (plan.bias_epilogue, &bias_ptr) {
            use sys::cublasLtMatmulDescAttributes_t as D;
            desc_attribute(plan.desc, D::CUBLASLT_MATMUL_DESC_BIAS_POINTER, *ptr);
        }
        // SAFETY: the layouts describe the buffers (shapes and strides checked above), which
        // the held resources keep alive until the product is enqueued; stream order keeps
        // them in place until it has run.
        lt::matmul(
            handle,
            plan.desc,
            (&alpha) as *const f32 as *const c_void,
            (&beta) as *const f32 as *const c_void,
            rhs_ptr as *const c_void,
            plan.layouts[0],
            lhs_ptr as *const c_void,
            plan.layouts[1],
            out_ptr as *const c_void,
            plan.layouts[2],
            out_ptr as *mut c_void,
            plan.layouts[2],
            &plan.algo,
            workspace as *mut c_void,
            WORKSPACE_BYTES,
            stream as sys::cudaStream_t,
        )
        .unwrap_or_else(|e| fail("product", (key, e)));
    }
    let bias_epilogue = plan.bias_epilogue;
    drop(bias_ptr);
    match (bias, bias_epilogue) {
        (BiasOperand::Add(b), false) => (Cube::float_add(out, b.clone()), false),
        (BiasOperand::Gradient(_), written) => (out, written),
        _ => (out, false),
    }
}

impl DenseKernels for Cube {
    fn dense_forward(
        x: CubeTensor,
        w: CubeTensor,
        b: CubeTensor,
        bf16: bool,
    ) -> (CubeTensor, CubeTensor, CubeTensor) {
        let (x, w, b) = (operand(x, bf16), operand(w, bf16), operand(b, false));
        let (y, _) = product(&x, &w, false, false, BiasOperand::Add(&b));
        (y, x, w)
    }

    /// The bias gradient comes from the weight gradient's product (cuBLASLt's `BGRADA`
    /// epilogue, summing the operand it reads: in bf16, `∂L/∂y` rounded to bf16 and summed
    /// in f32) where cuBLASLt has the epilogue for the shape, else from a column sum.
    fn dense_backward(
        x: CubeTensor,
        w: CubeTensor,
        dy: CubeTensor,
        bf16: bool,
        [want_dx, want_dw, want_db]: [bool; 3],
    ) -> [Option<CubeTensor>; 3] {
        let rows = dy.shape().dims::<3>()[1];
        let dy_f32 = dy.clone();
        let dy = operand(dy, bf16);
        let dx = want_dx.then(|| product(&dy, &w, false, true, BiasOperand::None).0);
        // The bias gradient rides on the weight gradient's product where both are wanted
        // and the bias is broadcast over rows.
        let (dw, from_product) = match (want_dw, want_db && rows > 1) {
            (false, _) => (None, None),
            (true, false) => (
                Some(product(&x, &dy, true, false, BiasOperand::None).0),
                None,
            ),
            (true, true) => {
                let [e, _, n] = dy.shape().dims::<3>();
                let buffer = empty_device_contiguous_dtype(
                    dy.client.clone(),
                    dy.device.clone(),
                    Shape::new([e, 1, n]),
                    DType::F32,
                );
                let (dw, written) = product(&x, &dy, true, false, BiasOperand::Gradient(&buffer));
                (Some(dw), written.then_some(buffer))
            }
        };
        let db = match (want_db, rows, from_product) {
            (false, _, _) => None,
            // With one row the bias is not broadcast: its gradient is `∂L/∂y` itself.
            (true, 1, _) => Some(dy_f32),
            (true, _, Some(db)) => Some(db),
            (true, _, None) => Some(crate::layer_norm::two_stage_column_sum::<Self>(dy_f32)),
        };
        [dx, dw, db]
    }
}

impl FusedDense for Cube {
    fn fused_dense(x: CubeTensor, w: CubeTensor, b: CubeTensor, bf16: bool) -> CubeTensor {
        Self::dense_forward(x, w, b, bf16).0
    }
}
