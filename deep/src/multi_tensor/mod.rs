//! The optimiser's step over a whole network in a handful of kernels: Adam with the
//! global-norm clip, and Polyak averaging ([`crate::params`] holds their definitions and
//! the composed form). burn 0.22 has no multi-tensor optimiser: its step is a dozen
//! operations per parameter tensor, and the copies that keep a recorded graph's state in
//! its buffers double that, so at D4RL's shapes the critic's step alone replayed 895
//! kernels (3.6 ms) and the Polyak update 378 (1.0 ms) of a 9.6-ms update on an H100
//! (BENCHMARKS.md, "Kernels per update"). The kernels here (`kernels.cu`, after PyTorch's
//! `multi_tensor_apply`) take up to 48 tensors per launch and update parameters, moments
//! and target critics in place:
//!
//! - the gradient's squared norm per parameter (and per group, the seeds of a population)
//!   in a fixed order: chunk sums, then each tensor's chunk sums;
//! - the clip coefficient per group, `min(1, max / (‖g‖ + 10⁻⁶))`;
//! - Adam's moments and parameters, operation by operation as the composed step rounds
//!   them (no FMA contraction), so the step's result is the composed one's bit for bit
//!   where the clip does not engage; where it does, the coefficient's norm is summed in
//!   another order than the composed one's (its last bits may differ);
//! - `θ̄ ← (1 − τ) θ̄ + τ θ`, bit for bit.
//!
//! On CUDA (builds with `cuda` and without burn's `fusion`) the fused step is the
//! default; [`CHOICE`] (or the environment variable [`ENV`]) picks the composed one, which
//! every other backend runs (the CPU's golden bits).

#[cfg(all(feature = "cuda", not(feature = "fusion")))]
mod cuda;

use crate::implementation::{Choice, Implementation};
use burn::tensor::{Device, Tensor};

/// Whether this build has the kernels: `cuda` without burn's operation fusion.
pub const BUILT: bool = cfg!(all(feature = "cuda", not(feature = "fusion")));

/// The environment variable the CLI reads the [`Implementation`] from: `composed` (burn's
/// operations, one parameter at a time) or `fused` (the multi-tensor kernels where
/// [`BUILT`], on CUDA devices).
pub const ENV: &str = "SUCCESSRL_OPTIMISER";

/// The process's choice, set by [`Choice::select`] or by [`ENV`] (the CLI reads it at
/// start).
pub static CHOICE: Choice = Choice::fused(ENV);

/// The implementation the optimiser runs on `device`: the selected one where the kernels
/// are built for the device (CUDA), the composed one elsewhere.
pub fn in_effect(device: &Device) -> Implementation {
    let fused = CHOICE.selected() == Implementation::Fused;
    match fused && BUILT && crate::device_kind::is_cube(device) {
        true => Implementation::Fused,
        false => Implementation::Composed,
    }
}

/// A buffer the kernels read or write: its device address and its length in f32s.
#[derive(Clone, Copy, Debug)]
#[cfg_attr(not(all(feature = "cuda", not(feature = "fusion"))), allow(dead_code))]
pub(crate) struct Slot {
    ptr: u64,
    len: usize,
}

/// Adam's constants for [`adam`] (see [`crate::params::Adam`]).
#[cfg_attr(not(all(feature = "cuda", not(feature = "fusion"))), allow(dead_code))]
pub(crate) struct Hyper {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// The global-norm clip, per group.
    pub clip: Option<f64>,
    /// Independent parameter groups: each parameter is `groups` equal blocks along its
    /// first axis (in memory, consecutive), each clipped on its own group's norm.
    pub groups: usize,
}

/// One segment of an Adam step: a parameter's buffer (or one group's part of it), its
/// gradient's, its offset in the flat moments, its length and its group.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(all(feature = "cuda", not(feature = "fusion"))), allow(dead_code))]
pub(crate) struct AdamSegment {
    pub param: u64,
    pub grad: u64,
    pub moment: usize,
    pub len: usize,
    pub group: usize,
}

/// The segments of an Adam step over `params` and their `grads` (same order and lengths)
/// in `groups` groups: each parameter's `groups` consecutive equal parts, in traversal
/// order, the moments laid out as the parameters are (flat, in that order). The segments'
/// order is the squares' `[parameter, group]`.
#[cfg_attr(not(all(feature = "cuda", not(feature = "fusion"))), allow(dead_code))]
fn segments(params: &[Slot], grads: &[Slot], groups: usize) -> Vec<AdamSegment> {
    assert_eq!(params.len(), grads.len(), "a gradient per parameter");
    let mut out = Vec::with_capacity(params.len() * groups);
    let mut offset = 0;
    for (p, d) in params.iter().zip(grads) {
        assert_eq!(p.len, d.len, "a gradient as long as its parameter");
        assert_eq!(p.len % groups, 0, "every parameter splits into its groups");
        let n = p.len / groups;
        for group in 0..groups {
            let at = (group * n * size_of::<f32>()) as u64;
            out.push(AdamSegment {
                param: p.ptr + at,
                grad: d.ptr + at,
                moment: offset + group * n,
                len: n,
                group,
            });
        }
        offset += p.len;
    }
    out
}

#[cfg(all(feature = "cuda", not(feature = "fusion")))]
mod with_kernels {
    use super::*;

    /// `t` as the kernels write it in place, and its buffer: contiguous f32, held only by
    /// the returned tensor (a copy where another tensor shares the buffer).
    pub(crate) fn claim<const D: usize>(t: Tensor<D>) -> (Tensor<D>, Slot) {
        let t = cuda::writable(cuda::cube(t));
        let (slot, _) = cuda::slot(&t);
        (cuda::tensor(t), slot)
    }

    /// `t` as the kernels read it, and its buffer (the tensor must outlive the launch).
    pub(crate) fn operand<const D: usize>(t: Tensor<D>) -> (Tensor<D>, Slot) {
        let t = cuda::readable(cuda::cube(t));
        let (slot, _) = cuda::slot(&t);
        (cuda::tensor(t), slot)
    }

    /// One Adam step (see the module's documentation) of the parameters `params` with the
    /// gradients `grads` (same order and lengths) and the flat moments `m`, `v` (the
    /// parameters' in that order), all claimed; `corrections` is
    /// `[lr/(1 − β₁ᵗ), √(1 − β₂ᵗ)]`. Returns the moments and the gradients' squared norms
    /// `[parameter, group]`.
    pub(crate) fn adam(
        params: &[Slot],
        grads: &[Slot],
        [m, v]: [Tensor<1>; 2],
        corrections: &Tensor<1>,
        hyper: &Hyper,
    ) -> ([Tensor<1>; 2], Tensor<1>) {
        let (m, v) = (cuda::writable(cuda::cube(m)), cuda::writable(cuda::cube(v)));
        let corrections = cuda::readable(cuda::cube(corrections.clone()));
        let (_, stream) = cuda::slot(&m);
        let g = hyper.groups;
        let segments = segments(params, grads, g);
        let grad_slots: Vec<Slot> = segments
            .iter()
            .map(|s| Slot {
                ptr: s.grad,
                len: s.len,
            })
            .collect();
        let squares = cuda::square_sums(&grad_slots, &m, stream);
        let coefficients = hyper
            .clip
            .map(|max| cuda::clip_coefficients(&squares, g, max, stream));
        cuda::adam(
            &segments,
            [&m, &v],
            &corrections,
            coefficients.as_ref(),
            hyper,
            stream,
        );
        ([cuda::tensor(m), cuda::tensor(v)], cuda::tensor(squares))
    }

    /// `θ̄ ← (1 − τ) θ̄ + τ θ` on every pair of claimed `targets` and `online` buffers.
    pub(crate) fn lerp(targets: &[Slot], online: &[(Tensor<1>, Slot)], tau: f64) {
        let Some((first, _)) = online.first() else {
            return;
        };
        let (_, stream) = cuda::slot(&cuda::cube(first.clone()));
        let online: Vec<Slot> = online.iter().map(|(_, s)| *s).collect();
        cuda::lerp(targets, &online, tau, stream);
    }
}

#[cfg(all(feature = "cuda", not(feature = "fusion")))]
pub(crate) use with_kernels::{adam, claim, lerp, operand};

#[cfg(not(all(feature = "cuda", not(feature = "fusion"))))]
mod without_kernels {
    //! The build has no kernels: [`super::in_effect`] is never fused, so nothing calls these.
    use super::*;

    const NOT_BUILT: &str = "the multi-tensor kernels are built only with `cuda`";

    pub(crate) fn claim<const D: usize>(_: Tensor<D>) -> (Tensor<D>, Slot) {
        unreachable!("{NOT_BUILT}")
    }

    pub(crate) fn operand<const D: usize>(_: Tensor<D>) -> (Tensor<D>, Slot) {
        unreachable!("{NOT_BUILT}")
    }

    pub(crate) fn adam(
        _: &[Slot],
        _: &[Slot],
        _: [Tensor<1>; 2],
        _: &Tensor<1>,
        _: &Hyper,
    ) -> ([Tensor<1>; 2], Tensor<1>) {
        unreachable!("{NOT_BUILT}")
    }

    pub(crate) fn lerp(_: &[Slot], _: &[(Tensor<1>, Slot)], _: f64) {
        unreachable!("{NOT_BUILT}")
    }
}

#[cfg(not(all(feature = "cuda", not(feature = "fusion"))))]
pub(crate) use without_kernels::{adam, claim, lerp, operand};

#[cfg(test)]
mod tests {
    use super::*;

    fn slot(ptr: u64, len: usize) -> Slot {
        Slot { ptr, len }
    }

    /// Two parameters of 6 and 4 elements in two groups: each splits into two consecutive
    /// halves (addresses 4 bytes an element apart), the moments follow the parameters'
    /// order, and the segments come `[parameter, group]` as the squares do.
    #[test]
    fn segments_split_each_parameter_into_its_groups() {
        let params = [slot(1000, 6), slot(5000, 4)];
        let grads = [slot(2000, 6), slot(7000, 4)];
        let got = segments(&params, &grads, 2);
        let want = [
            (1000, 2000, 0, 3, 0),
            (1012, 2012, 3, 3, 1),
            (5000, 7000, 6, 2, 0),
            (5008, 7008, 8, 2, 1),
        ];
        assert_eq!(got.len(), want.len());
        for (s, (param, grad, moment, len, group)) in got.iter().zip(want) {
            assert_eq!(
                *s,
                AdamSegment {
                    param,
                    grad,
                    moment,
                    len,
                    group
                }
            );
        }
        // One group: one segment per parameter, the whole of it.
        let one = segments(&params, &grads, 1);
        assert_eq!(
            one.iter().map(|s| (s.len, s.moment)).collect::<Vec<_>>(),
            [(6, 0), (4, 6)]
        );
    }

    /// The CPU runs burn's composed step whatever is selected (the golden tests' bits).
    #[test]
    fn the_cpu_runs_the_composed_step() {
        assert_eq!(in_effect(&Device::flex()), Implementation::Composed);
    }
}
