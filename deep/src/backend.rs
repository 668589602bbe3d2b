//! The compute backends by name: burn 0.22 selects them through the device.

pub use burn::tensor::Device;

/// `flex` (burn's recommended CPU backend, the default), `ndarray` (with the `ndarray`
/// feature) or `cuda` (with the `cuda` feature; GPU 0).
pub fn device(name: &str) -> Result<Device, String> {
    match name {
        "flex" | "cpu" => Ok(Device::flex()),
        "ndarray" => ndarray(),
        "cuda" => cuda(),
        other => Err(format!("unknown backend `{other}` (flex, ndarray, cuda)")),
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

#[cfg(feature = "cuda")]
fn cuda() -> Result<Device, String> {
    Ok(Device::cuda(0))
}

#[cfg(not(feature = "cuda"))]
fn cuda() -> Result<Device, String> {
    Err(not_compiled_in("cuda"))
}

#[cfg(not(all(feature = "ndarray", feature = "cuda")))]
fn not_compiled_in(name: &str) -> String {
    format!("backend `{name}` is not compiled in: rebuild with `--features {name}`")
}
