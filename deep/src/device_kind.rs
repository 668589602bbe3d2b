//! Which kind of device a tensor lives on: the test the fused operations (the LayerNorm's
//! kernels, the dense layers' cuBLASLt products) make before they run, kept apart from
//! [`crate::backend`] (which opens devices by name and checks what they need).

use burn::tensor::Device;

/// Whether `device` (or the device under its autodiff) is flex, burn's CPU backend (where
/// the project's own CPU passes run: the fused LayerNorm, C51's projection weights).
pub fn is_flex(device: &Device) -> bool {
    matches!(
        device.clone().inner().as_dispatch(),
        burn::backend::DispatchDevice::Flex(_)
    )
}

/// Whether `device` (or the device under its autodiff) is a CubeCL one (CUDA here; always
/// false in builds without the `cuda` feature).
pub fn is_cube(device: &Device) -> bool {
    #[cfg(feature = "cuda")]
    return matches!(
        device.clone().inner().as_dispatch(),
        burn::backend::DispatchDevice::Cube(_)
    );
    #[cfg(not(feature = "cuda"))]
    {
        let _ = device;
        false
    }
}
