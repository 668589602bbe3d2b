//! The compute backends by name: burn 0.22 selects them through the device.

use burn::tensor::Device;

/// `flex` (burn's recommended CPU backend, the default), `ndarray` (with the `ndarray`
/// feature) or `cuda` (with the `cuda` feature; GPU 0).
pub fn device(name: &str) -> Result<Device, String> {
    match name {
        "flex" | "cpu" => Ok(Device::flex()),
        #[cfg(feature = "ndarray")]
        "ndarray" => Ok(Device::ndarray()),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(0)),
        "ndarray" | "cuda" => Err(format!(
            "backend `{name}` is not compiled in: rebuild with `--features {name}`"
        )),
        other => Err(format!("unknown backend `{other}` (flex, ndarray, cuda)")),
    }
}
