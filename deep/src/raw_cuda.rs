//! Work the project enqueues itself on CubeCL's CUDA stream, beside burn-cuda's kernels:
//! the dense layers' cuBLASLt products (`dense/cublaslt.rs`) and the multi-tensor
//! optimiser kernels (`multi_tensor/cuda.rs`, CUDA C++ compiled here by NVRTC:
//! [`compile`]). Each call takes its buffers' device
//! addresses and the stream from `ComputeClient::get_resource` (the vendored cubecl-cuda's
//! patch adds the stream and makes a recording guard the buffers' pages;
//! deep/vendor/cubecl-cuda/PATCH.md), so the work is ordered with burn's kernels and
//! recorded with them in an update graph.

use burn_cubecl::tensor::CubeTensor;
use cudarc::driver::result as driver;
use cudarc::driver::sys::{CUcontext, CUfunction, CUstream};
use std::ffi::{CString, c_void};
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

/// CUDA C++ `source` compiled by NVRTC for GPU 0's architecture and loaded into
/// cubecl-cuda's context (for the process's lifetime); the entry points named `names`.
pub(crate) fn compile(source: &str, names: &[&str]) -> Result<Vec<CUfunction>, String> {
    use cudarc::driver::sys::CUdevice_attribute::*;
    use cudarc::nvrtc::result as nvrtc;
    make_current()?;
    let e = |e: &dyn std::fmt::Debug| format!("{e:?}");
    let dev = driver::device::get(0).map_err(|x| e(&x))?;
    // SAFETY: read-only attributes of a valid device.
    let (major, minor) = unsafe {
        (
            driver::device::get_attribute(dev, CU_DEVICE_ATTRIBUTE_COMPUTE_CAPABILITY_MAJOR),
            driver::device::get_attribute(dev, CU_DEVICE_ATTRIBUTE_COMPUTE_CAPABILITY_MINOR),
        )
    };
    let (major, minor) = (major.map_err(|x| e(&x))?, minor.map_err(|x| e(&x))?);
    let source = CString::new(source).map_err(|x| e(&x))?;
    let program = nvrtc::create_program(&source, None).map_err(|x| e(&x))?;
    let options = [format!("--gpu-architecture=compute_{major}{minor}")];
    // SAFETY: a live program, compiled once; its log and PTX read after compilation.
    let ptx = unsafe {
        if nvrtc::compile_program(program, &options).is_err() {
            let log = nvrtc::get_program_log(program).map_err(|x| e(&x))?;
            let log = std::ffi::CStr::from_ptr(log.as_ptr()).to_string_lossy();
            return Err(format!("NVRTC: {log}"));
        }
        let ptx = nvrtc::get_ptx(program).map_err(|x| e(&x))?;
        nvrtc::destroy_program(program).map_err(|x| e(&x))?;
        ptx
    };
    // SAFETY: NUL-terminated PTX; the module stays loaded for the process's lifetime.
    let module =
        unsafe { driver::module::load_data(ptx.as_ptr() as *const c_void) }.map_err(|x| e(&x))?;
    names
        .iter()
        .map(|name| {
            let name = CString::new(*name).map_err(|x| e(&x))?;
            // SAFETY: a loaded module and one of its entry points.
            unsafe { driver::module::get_function(module, name) }.map_err(|x| e(&x))
        })
        .collect()
}

/// Launches `f` on a `grid` of `block`-thread blocks on `stream` (nothing for an empty
/// grid), `args` pointing at each argument's value.
///
/// # Safety
/// `args` match `f`'s parameters in number, order and type, and every address they carry
/// is a live buffer of the lengths the kernel reads and writes.
pub(crate) unsafe fn launch(
    f: CUfunction,
    grid: (u32, u32, u32),
    block: u32,
    stream: CUstream,
    args: &mut [*mut c_void],
) -> Result<(), String> {
    if grid.0 == 0 || grid.1 == 0 || grid.2 == 0 {
        return Ok(());
    }
    make_current()?;
    unsafe { driver::launch_kernel(f, grid, (block, 1, 1), 0, stream, args) }
        .map_err(|e| format!("{e:?}"))
}

/// A pointer to `value`, as [`launch`] takes each argument.
pub(crate) fn arg<T>(value: &mut T) -> *mut c_void {
    value as *mut T as *mut c_void
}
