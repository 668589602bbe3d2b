//! The multi-tensor kernels on burn-cuda (`kernels.cu`, compiled by NVRTC at their first
//! launch), enqueued on CubeCL's stream ([`crate::raw_cuda`]) so that they run in order
//! with burn's kernels and are recorded with them in an update graph. Tables of up to
//! [`SEGMENTS`] addresses and lengths travel in each launch's parameters (a graph records
//! parameters by value), so a launch reads no host memory when it is replayed.

use super::{AdamSegment, Hyper, Slot};
use crate::raw_cuda::arg;
use burn::backend::Cube;
use burn::tensor::{DType, Shape};
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::ops::numeric::empty_device_contiguous_dtype;
use burn_cubecl::tensor::CubeTensor;
use cudarc::driver::sys::{CUfunction, CUstream};
use std::ffi::c_void;
use std::sync::OnceLock;

/// Tensors per launch, sums per segment-sum launch, elements per block and threads per
/// block: `kernels.cu`'s `SEGMENTS`, `SUMS`, `CHUNK`, `THREADS` (its tables' sizes).
const SEGMENTS: usize = 48;
const SUMS: usize = 256;
const CHUNK: usize = 4096;
const THREADS: u32 = 256;

const SOURCE: &str = include_str!("kernels.cu");

fn fail(what: &str, e: impl std::fmt::Debug) -> ! {
    panic!(
        "multi-tensor optimiser kernels, {what}: {e:?} (SUCCESSRL_OPTIMISER=composed runs burn's \
         operations instead)"
    )
}

#[repr(C)]
struct SquareTable {
    x: [u64; SEGMENTS],
    len: [u32; SEGMENTS],
    first_block: [u32; SEGMENTS + 1],
    count: u32,
    first_partial: u32,
}

#[repr(C)]
struct SegmentTable {
    first_partial: [u32; SUMS + 1],
    count: u32,
    first_segment: u32,
}

#[repr(C)]
struct AdamTable {
    p: [u64; SEGMENTS],
    g: [u64; SEGMENTS],
    moment: [u32; SEGMENTS],
    len: [u32; SEGMENTS],
    group: [u32; SEGMENTS],
    first_block: [u32; SEGMENTS + 1],
    count: u32,
}

#[repr(C)]
struct LerpTable {
    target: [u64; SEGMENTS],
    online: [u64; SEGMENTS],
    len: [u32; SEGMENTS],
    first_block: [u32; SEGMENTS + 1],
    count: u32,
}

// The tables' sizes as NVRTC lays out kernels.cu's structs (their PTX parameters).
const _: () = assert!(size_of::<SquareTable>() == 784);
const _: () = assert!(size_of::<SegmentTable>() == 1036);
const _: () = assert!(size_of::<AdamTable>() == 1544);
const _: () = assert!(size_of::<LerpTable>() == 1160);

struct Kernels {
    square_sums: CUfunction,
    segment_sums: CUfunction,
    clip: CUfunction,
    adam: CUfunction,
    lerp: CUfunction,
}

// SAFETY: function handles of a module loaded once and never unloaded; the driver API may
// launch them from any thread with their context current.
unsafe impl Send for Kernels {}
unsafe impl Sync for Kernels {}

static KERNELS: OnceLock<Result<Kernels, String>> = OnceLock::new();

/// `kernels.cu` compiled for GPU 0's architecture and loaded into cubecl-cuda's context.
fn compile() -> Result<Kernels, String> {
    let names = ["square_sums", "segment_sums", "clip", "adam", "lerp"]
        .map(|n| format!("successrl_multi_tensor_{n}"));
    let f = crate::raw_cuda::compile(SOURCE, &names.each_ref().map(String::as_str))?;
    Ok(Kernels {
        square_sums: f[0],
        segment_sums: f[1],
        clip: f[2],
        adam: f[3],
        lerp: f[4],
    })
}

fn kernels() -> &'static Kernels {
    match KERNELS.get_or_init(compile) {
        Ok(k) => k,
        Err(e) => fail("compiling", e),
    }
}

/// Launches `f` on `blocks` blocks of [`THREADS`] on `stream`, `args` pointing at each
/// argument's value.
///
/// # Safety
/// `args` match `f`'s parameters in number, order and type, and every address they carry
/// is a live buffer of the lengths they give.
unsafe fn launch(f: CUfunction, blocks: usize, stream: CUstream, args: &mut [*mut c_void]) {
    let blocks = u32::try_from(blocks).unwrap_or_else(|_| fail("grid", blocks));
    unsafe { crate::raw_cuda::launch(f, (blocks, 1, 1), THREADS, stream, args) }
        .unwrap_or_else(|e| fail("launch", e));
}

/// `t` as the kernels read it: contiguous f32 (a copy where it is not).
pub(super) fn readable(t: CubeTensor) -> CubeTensor {
    assert_eq!(t.dtype, DType::F32, "the optimiser's tensors are f32");
    into_contiguous(t)
}

/// `t` as the kernels write it in place: [`readable`], and held only by the caller (a copy
/// where another tensor shares its buffer, whose value must not change).
pub(super) fn writable(t: CubeTensor) -> CubeTensor {
    let t = readable(t);
    match t.can_mut() {
        true => t,
        false => t.copy(),
    }
}

/// `t`'s buffer (address and length) and the stream its work is ordered on.
pub(super) fn slot(t: &CubeTensor) -> (Slot, CUstream) {
    let (ptr, stream, _) = crate::raw_cuda::resource(t).unwrap_or_else(|e| fail("buffer", e));
    let len = t.meta.shape().num_elements();
    (Slot { ptr, len }, stream)
}

/// Blocks of [`CHUNK`] elements per segment of `lens`: `first_block` (cumulative, one
/// more entry than `lens`) and the total.
fn blocks<const N: usize>(lens: &[usize], first_block: &mut [u32; N]) -> usize {
    let mut total = 0usize;
    for (i, &n) in lens.iter().enumerate() {
        first_block[i] = total as u32;
        total += n.div_ceil(CHUNK);
    }
    first_block[lens.len()] = total as u32;
    total
}

fn len32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or_else(|_| fail("a tensor of 2^32 elements or more", n))
}

fn new_f32(like: &CubeTensor, n: usize) -> CubeTensor {
    empty_device_contiguous_dtype(
        like.client.clone(),
        like.device.clone(),
        Shape::new([n]),
        DType::F32,
    )
}

/// The sum of squares of each segment `(address, length)`, in one tensor (`like`'s device),
/// summed in a fixed order: chunk sums, then each segment's chunk sums.
pub(super) fn square_sums(segments: &[Slot], like: &CubeTensor, stream: CUstream) -> CubeTensor {
    let k = kernels();
    let chunks: Vec<usize> = segments.iter().map(|s| s.len.div_ceil(CHUNK)).collect();
    let partial_count: usize = chunks.iter().sum();
    let partials = new_f32(like, partial_count.max(1));
    let squares = new_f32(like, segments.len());
    let (partials_slot, _) = slot(&partials);
    let (squares_slot, _) = slot(&squares);
    let mut first_partial = 0usize;
    for part in segments.chunks(SEGMENTS) {
        let mut t = SquareTable {
            x: [0; SEGMENTS],
            len: [0; SEGMENTS],
            first_block: [0; SEGMENTS + 1],
            count: part.len() as u32,
            first_partial: len32(first_partial),
        };
        for (i, s) in part.iter().enumerate() {
            t.x[i] = s.ptr;
            t.len[i] = len32(s.len);
        }
        let lens: Vec<usize> = part.iter().map(|s| s.len).collect();
        let n = blocks(&lens, &mut t.first_block);
        let mut out = partials_slot.ptr;
        // SAFETY: the table's addresses are live buffers of the lengths it gives; `partials`
        // has a slot for every block.
        unsafe { launch(k.square_sums, n, stream, &mut [arg(&mut t), arg(&mut out)]) };
        first_partial += n;
    }
    let mut first_partial = 0usize;
    for (j, part) in chunks.chunks(SUMS).enumerate() {
        let mut t = SegmentTable {
            first_partial: [0; SUMS + 1],
            count: part.len() as u32,
            first_segment: len32(j * SUMS),
        };
        for (i, &c) in part.iter().enumerate() {
            t.first_partial[i] = len32(first_partial);
            first_partial += c;
        }
        t.first_partial[part.len()] = len32(first_partial);
        let (mut input, mut output) = (partials_slot.ptr, squares_slot.ptr);
        // SAFETY: partial indices below `partial_count`, segment indices below its length.
        unsafe {
            launch(
                k.segment_sums,
                part.len(),
                stream,
                &mut [arg(&mut t), arg(&mut input), arg(&mut output)],
            )
        };
    }
    squares
}

/// Each group's clip coefficient from `squares` laid out `[parameter, group]`.
pub(super) fn clip_coefficients(
    squares: &CubeTensor,
    groups: usize,
    max: f64,
    stream: CUstream,
) -> CubeTensor {
    let coefficients = new_f32(squares, groups);
    let (mut input, _) = slot(squares);
    let (mut output, _) = slot(&coefficients);
    let mut params = len32(input.len / groups);
    let mut groups32 = len32(groups);
    let mut max = max as f32;
    // SAFETY: `squares` holds `params · groups` values, `coefficients` `groups`.
    unsafe {
        launch(
            kernels().clip,
            groups,
            stream,
            &mut [
                arg(&mut input.ptr),
                arg(&mut params),
                arg(&mut groups32),
                arg(&mut max),
                arg(&mut output.ptr),
            ],
        )
    };
    coefficients
}

/// Adam on every segment, moments `m`, `v` and the parameters written in place.
pub(super) fn adam(
    segments: &[AdamSegment],
    moments: [&CubeTensor; 2],
    corrections: &CubeTensor,
    coefficients: Option<&CubeTensor>,
    hyper: &Hyper,
    stream: CUstream,
) {
    let k = kernels();
    let (m, _) = slot(moments[0]);
    let (v, _) = slot(moments[1]);
    let (c, _) = slot(corrections);
    let coefficients = coefficients.map_or(0, |t| slot(t).0.ptr);
    let f = |x: f64| x as f32;
    let mut scalars = [
        f(hyper.beta1),
        f(1.0 - hyper.beta1),
        f(hyper.beta2),
        f(1.0 - hyper.beta2),
        f(hyper.eps),
    ];
    for part in segments.chunks(SEGMENTS) {
        let mut t = AdamTable {
            p: [0; SEGMENTS],
            g: [0; SEGMENTS],
            moment: [0; SEGMENTS],
            len: [0; SEGMENTS],
            group: [0; SEGMENTS],
            first_block: [0; SEGMENTS + 1],
            count: part.len() as u32,
        };
        for (i, s) in part.iter().enumerate() {
            t.p[i] = s.param;
            t.g[i] = s.grad;
            t.moment[i] = len32(s.moment);
            t.len[i] = len32(s.len);
            t.group[i] = len32(s.group);
        }
        let lens: Vec<usize> = part.iter().map(|s| s.len).collect();
        let n = blocks(&lens, &mut t.first_block);
        let (mut m, mut v, mut c, mut coefficients) = (m.ptr, v.ptr, c.ptr, coefficients);
        let [b1, ob1, b2, ob2, eps] = &mut scalars;
        // SAFETY: the segments lie inside their parameters, gradients and the moments.
        unsafe {
            launch(
                k.adam,
                n,
                stream,
                &mut [
                    arg(&mut t),
                    arg(&mut m),
                    arg(&mut v),
                    arg(&mut c),
                    arg(&mut coefficients),
                    arg(b1),
                    arg(ob1),
                    arg(b2),
                    arg(ob2),
                    arg(eps),
                ],
            )
        };
    }
}

/// `target ← (1 − τ) target + τ online` on every pair of buffers.
pub(super) fn lerp(targets: &[Slot], online: &[Slot], tau: f64, stream: CUstream) {
    let k = kernels();
    let (mut keep, mut tau) = ((1.0 - tau) as f32, tau as f32);
    let pairs: Vec<(&Slot, &Slot)> = targets.iter().zip(online).collect();
    for part in pairs.chunks(SEGMENTS) {
        let mut t = LerpTable {
            target: [0; SEGMENTS],
            online: [0; SEGMENTS],
            len: [0; SEGMENTS],
            first_block: [0; SEGMENTS + 1],
            count: part.len() as u32,
        };
        for (i, (a, b)) in part.iter().enumerate() {
            assert_eq!(a.len, b.len, "target and online share a structure");
            t.target[i] = a.ptr;
            t.online[i] = b.ptr;
            t.len[i] = len32(a.len);
        }
        let lens: Vec<usize> = part.iter().map(|(a, _)| a.len).collect();
        let n = blocks(&lens, &mut t.first_block);
        // SAFETY: each pair is two live buffers of the same length.
        unsafe {
            launch(
                k.lerp,
                n,
                stream,
                &mut [arg(&mut t), arg(&mut keep), arg(&mut tau)],
            )
        };
    }
}

/// The CubeCL tensor of `t` (a tensor on a CUDA device, outside autodiff).
pub(super) fn cube<const D: usize>(t: burn::tensor::Tensor<D>) -> CubeTensor {
    t.try_into_primitive::<Cube>()
        .unwrap_or_else(|e| fail("a tensor off the CUDA backend", e))
}

/// `t` back as a burn tensor.
pub(super) fn tensor<const D: usize>(t: CubeTensor) -> burn::tensor::Tensor<D> {
    burn::tensor::Tensor::from_primitive::<Cube>(t)
}
