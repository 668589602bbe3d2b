//! Work the project enqueues itself on CubeCL's CUDA stream, beside burn-cuda's kernels:
//! the dense layers' cuBLASLt products (`dense/cublaslt.rs`) and the multi-tensor
//! optimiser kernels (`multi_tensor/cuda.rs`). Each call takes its buffers' device
//! addresses and the stream from `ComputeClient::get_resource` (the vendored cubecl-cuda's
//! patch adds the stream and makes a recording guard the buffers' pages;
//! deep/vendor/cubecl-cuda/PATCH.md), so the work is ordered with burn's kernels and
//! recorded with them in an update graph.

use burn_cubecl::tensor::CubeTensor;
use cudarc::driver::result as driver;
use cudarc::driver::sys::{CUcontext, CUstream};
use std::sync::OnceLock;

/// cubecl-cuda's server, whose resources carry the device pointer and the stream.
type Server = <cubecl_cuda::CudaRuntime as cubecl_runtime::runtime::Runtime>::Server;

/// GPU 0's primary context (the only device `--backend cuda` opens), which cubecl-cuda
/// runs on.
struct Context(CUcontext);

// SAFETY: a context handle may be made current on any thread.
unsafe impl Send for Context {}
unsafe impl Sync for Context {}

static PRIMARY: OnceLock<Result<Context, String>> = OnceLock::new();

/// Makes GPU 0's primary context current on the calling thread: allocations, module loads
/// and launches through the driver API need it, whichever thread runs the update.
pub(crate) fn make_current() -> Result<(), String> {
    let ctx = PRIMARY.get_or_init(|| {
        driver::init()
            .and_then(|()| driver::device::get(0))
            .and_then(|dev| unsafe { driver::primary_ctx::retain(dev) })
            .map(Context)
            .map_err(|e| format!("{e:?}"))
    });
    match ctx {
        // SAFETY: a live context, retained above for the process's lifetime.
        Ok(ctx) => unsafe { driver::ctx::set_current(ctx.0) }.map_err(|e| format!("{e:?}")),
        Err(e) => Err(e.clone()),
    }
}

/// `t`'s device address and the stream to enqueue work on it; the buffer stays allocated
/// while the returned guard lives (and, once the work is enqueued, stream order keeps it
/// in place until the work has run).
pub(crate) fn resource(t: &CubeTensor) -> Result<(u64, CUstream, impl Sized + use<>), String> {
    let r = t
        .client
        .get_resource::<Server>(t.handle.clone())
        .map_err(|e| format!("{e:?}"))?;
    let (ptr, stream) = (r.resource().ptr, r.resource().stream);
    Ok((ptr, stream, r))
}
