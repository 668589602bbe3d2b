//! Phase marks for kernel profiles: with `SUCCESSRL_PHASE_MARKS=1` in a CUDA build, the
//! update launches one tiny marker kernel (`phase_mark_kernel`) before each of its phases,
//! with as many blocks as the phase's number ([`Phase`]), so a per-kernel profile (Nsight
//! Compute's `ncu`, which lists every launch with its grid) can be cut into the update's
//! phases: critic loss, its backward pass, its optimiser step, and so on
//! (`benches/gpu_count.py`). Off (the default), nothing is launched; on other backends the
//! marks do nothing.

use burn::backend::{Backend, backend_extension, tensor::FloatTensor};
use burn::tensor::{Device, Tensor};
use std::sync::OnceLock;

/// The environment variable that turns the marks on (`1`).
pub const ENV: &str = "SUCCESSRL_PHASE_MARKS";

/// The update's phases in their order (`agent/update.rs`); a mark's grid is the number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The critics' targets and loss (forward passes of the actor, the target and online critics).
    CriticLoss = 1,
    CriticBackward = 2,
    /// Gradient clipping and Adam on the critics.
    CriticStep = 3,
    /// The actor's sample and the frozen critics' readout, the actor's loss.
    ActorLoss = 4,
    ActorBackward = 5,
    ActorStep = 6,
    /// The temperature's loss, backward pass and step.
    Temperature = 7,
    /// The Polyak average of the target critics.
    Polyak = 8,
    /// The scalars the update returns.
    Outputs = 9,
}

fn enabled() -> bool {
    static ON: OnceLock<bool> = OnceLock::new();
    *ON.get_or_init(|| std::env::var(ENV).is_ok_and(|v| v == "1"))
}

/// Marks the start of `phase` on `device`'s stream (see the module's documentation).
pub fn mark(phase: Phase, device: &Device) {
    if enabled() && crate::backend::is_cube(device) {
        let t: Tensor<1> = Tensor::empty([1], device);
        let t = t.inner().into_dispatch();
        drop(<burn::backend::Dispatch as PhaseMark>::phase_mark(
            t,
            phase as u32,
        ));
    }
}

/// The marker as a backend operation on untracked tensors: a kernel of `phase` blocks on
/// CubeCL, nothing on flex. It returns its input (written on CubeCL).
#[backend_extension(Cube: cfg(all(feature = "cuda", not(feature = "fusion"))), Flex)]
pub trait PhaseMark: Backend {
    fn phase_mark(t: FloatTensor<Self>, phase: u32) -> FloatTensor<Self>;
}

impl PhaseMark for burn::backend::Flex {
    fn phase_mark(t: FloatTensor<Self>, _phase: u32) -> FloatTensor<Self> {
        t
    }
}

#[cfg(all(feature = "cuda", not(feature = "fusion")))]
mod cube {
    use burn::backend::Cube;
    use burn_cubecl::tensor::CubeTensor;
    use cubecl::prelude::*;

    /// Writes 1 to `out[0]`; launched with as many one-unit cubes as the phase's number.
    #[cube(launch)]
    fn phase_mark_kernel<F: Float>(out: &mut Tensor<F>, #[define(F)] _dtype: ElemType) {
        if CUBE_POS == 0 {
            out[0] = F::new(1.0_f32);
        }
    }

    impl super::PhaseMark for Cube {
        fn phase_mark(t: CubeTensor, phase: u32) -> CubeTensor {
            let dtype = burn_backend::cubecl::dtype_to_storage_type(t.dtype);
            let client = t.client.clone();
            phase_mark_kernel::launch(
                &client,
                CubeCount::Static(phase, 1, 1),
                CubeDim::new_1d(1),
                t.clone().into_tensor_arg(),
                dtype,
            );
            t
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marks_do_nothing_on_the_cpu() {
        // Whatever the environment says, a flex device gets no kernel and no error.
        mark(Phase::CriticLoss, &Device::flex());
        mark(Phase::Outputs, &Device::flex().autodiff());
    }
}
