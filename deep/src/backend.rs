//! The compute backends by name: burn 0.22 selects them through the device.

pub use burn::tensor::Device;

/// The backends this build has, for `--backend`'s possible values (the others are
/// features: `ndarray`, `cuda`, `tch`).
pub const COMPILED: &[&str] = &[
    "flex",
    #[cfg(feature = "ndarray")]
    "ndarray",
    #[cfg(feature = "cuda")]
    "cuda",
    #[cfg(feature = "tch")]
    "tch",
    #[cfg(feature = "tch")]
    "tch-cuda",
];

pub use crate::device_kind::{is_cube, is_flex};

/// `flex` (burn's recommended CPU backend, the default), `ndarray` (with the `ndarray`
/// feature), `cuda` (with the `cuda` feature; GPU 0), or burn's LibTorch backend `tch`
/// (CPU) / `tch-cuda` (GPU 0) with the `tch` feature.
pub fn device(name: &str) -> Result<Device, String> {
    match name {
        "flex" | "cpu" => Ok(Device::flex()),
        "ndarray" => ndarray(),
        "cuda" => cuda(),
        "tch" => libtorch(false),
        "tch-cuda" => libtorch(true),
        other => Err(format!(
            "unknown backend `{other}` (flex, ndarray, cuda, tch, tch-cuda)"
        )),
    }
}

#[cfg(feature = "ndarray")]
fn ndarray() -> Result<Device, String> {
    Ok(Device::ndarray())
}

#[cfg(not(feature = "ndarray"))]
fn ndarray() -> Result<Device, String> {
    Err(not_compiled_in("ndarray"))
}

/// GPU 0, after checking that the CUDA driver loads and sees a GPU: without one, burn-cuda
/// panics in a worker thread instead of returning an error.
#[cfg(feature = "cuda")]
fn cuda() -> Result<Device, String> {
    use cudarc::driver::{result, sys};
    // SAFETY: only tries to load the driver library; no function of it is called.
    if !unsafe { sys::is_culib_present() } {
        return Err(
            "backend `cuda`: no CUDA driver (libcuda.so) on this machine; \
                    it needs an NVIDIA GPU and its driver"
                .into(),
        );
    }
    let gpus = result::init()
        .and_then(|()| result::device::get_count())
        .map_err(|e| format!("backend `cuda`: the CUDA driver does not start: {e}"))?;
    if gpus < 1 {
        return Err("backend `cuda`: the CUDA driver sees no GPU".into());
    }
    // The dense layers' products load cuBLASLt on first use, where a missing library
    // could only panic inside an update: check it here, once.
    let fused = crate::dense::selected() == crate::implementation::Implementation::Fused;
    // SAFETY: only tries to load the library; no function of it is called.
    if crate::dense::CUBLASLT_BUILT
        && fused
        && !unsafe { cudarc::cublaslt::sys::is_culib_present() }
    {
        return Err(format!(
            "backend `cuda`: the dense layers' products need cuBLASLt (libcublasLt.so of the \
             CUDA toolkit: put its lib64 on LD_LIBRARY_PATH), or set {}=composed for \
             burn-cuda's own products",
            crate::dense::ENV
        ));
    }
    Ok(Device::cuda(0))
}

#[cfg(not(feature = "cuda"))]
fn cuda() -> Result<Device, String> {
    Err(not_compiled_in("cuda"))
}

// burn 0.22 deprecates its LibTorch backend; it stays here as the cuBLAS route for GPUs on
// which burn-cuda's own matrix products are slow (BENCHMARKS.md, GPU update).
#[cfg(feature = "tch")]
#[allow(deprecated)]
fn libtorch(gpu: bool) -> Result<Device, String> {
    Ok(match gpu {
        true => Device::libtorch_cuda(0),
        false => Device::libtorch(),
    })
}

#[cfg(not(feature = "tch"))]
fn libtorch(_gpu: bool) -> Result<Device, String> {
    Err(not_compiled_in("tch"))
}

#[cfg(not(all(feature = "ndarray", feature = "cuda", feature = "tch")))]
fn not_compiled_in(name: &str) -> String {
    format!("backend `{name}` is not compiled in: rebuild with `--features {name}`")
}
