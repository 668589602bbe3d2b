//! Whole-module parameter operations, all walking a module's float parameters in its
//! (deterministic) traversal order: Adam with global-norm clipping, Polyak averaging,
//! snapshots for checkpoints, and the non-finite check. Adam and Polyak are written here
//! as burn's composed operations (every backend); on CUDA the same arithmetic runs as
//! multi-tensor kernels ([`crate::multi_tensor`]).

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::kind::Basic;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// One parameter tensor by traversal path (`blocks.3.first.weight`), shape and values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NamedTensor {
    pub path: String,
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// Adam (Kingma & Ba 2015) exactly as `torch.optim.Adam` computes it (bias corrections
/// applied to the step size and to `√v`), on the global gradient norm clipped like
/// `torch.nn.utils.clip_grad_norm_` when `clip` is set (Tables 2–3: 100).
#[derive(Clone, Debug)]
pub struct Adam {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Completed steps (the bias-correction exponent).
    pub steps: u64,
    /// First and second moments of every parameter that has had a gradient, flattened and
    /// concatenated in traversal order: a step is a dozen operations on two long vectors
    /// rather than a dozen per parameter (hundreds of small kernels on a GPU).
    moments: Option<(Tensor<1>, Tensor<1>)>,
    /// `(traversal index, length)` of each parameter in the flat moments.
    layout: Vec<(usize, usize)>,
    /// This step's bias corrections (written by [`Adam::schedule`]).
    corrections: Option<Tensor<1>>,
    /// Independent parameter groups (the seeds of a population): every parameter is `G`
    /// equal blocks along its first axis, and each block's gradient is clipped on its own
    /// group's norm, so seeds stay independent. Moments are elementwise anyway.
    pub groups: usize,
}

impl Default for Adam {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            steps: 0,
            moments: None,
            layout: Vec::new(),
            corrections: None,
            groups: 1,
        }
    }
}

impl Adam {
    /// PyTorch's defaults (β = (0.9, 0.999)) with the given ε.
    pub fn with_eps(eps: f64) -> Self {
        Self {
            eps,
            ..Self::default()
        }
    }

    /// The same optimiser for `groups` independent parameter groups (see [`Adam::groups`]).
    pub fn grouped(self, groups: usize) -> Self {
        Self { groups, ..self }
    }

    /// The host's half of a step, before the device's ([`Adam::step`]): counts the step and
    /// writes its bias corrections `[lr/(1 − β₁ᵗ), √(1 − β₂ᵗ)]` into a device tensor, in
    /// place once it exists, so that a captured update graph reads each step's values
    /// rather than the ones of the step it was recorded on. Returns whether they were
    /// written into their own buffer ([`overwrite`]).
    pub fn schedule(&mut self, lr: f64, device: &Device) -> bool {
        self.steps += 1;
        let t = self.steps as i32;
        let values = [
            (lr / (1.0 - self.beta1.powi(t))) as f32,
            (1.0 - self.beta2.powi(t)).sqrt() as f32,
        ];
        overwrite(
            &mut self.corrections,
            TensorData::new(values.to_vec(), [2]),
            device,
        )
    }

    /// One update of `module` with `grads` (from `GradientsParams::from_grads`), all on the
    /// device (nothing is read back, so the step can be recorded in an update graph): the
    /// module is taken by value; with `keep` its parameters and the moments stay in their
    /// own buffers (see [`advance`]). Returns the updated module and the gradients' squared
    /// norms, read later with [`GradSquares::norm`]. Parameters without a gradient keep
    /// their value and moments. Call [`Adam::schedule`] first.
    pub fn step<M: Module>(
        &mut self,
        module: M,
        grads: &GradientsParams,
        clip: Option<f64>,
        keep: bool,
    ) -> (M, GradSquares) {
        let groups = self.groups;
        let fused = first_device(&module).is_some_and(|device| {
            crate::multi_tensor::in_effect(&device) == crate::implementation::Implementation::Fused
        });
        let squares = match (fused, clip.is_some()) {
            (true, _) => Squares::Skipped,
            (false, true) => Squares::FixedOrder,
            (false, false) => Squares::Reported,
        };
        let mut norm = GradNorm::new(grads, groups, squares);
        module.visit(&mut norm);
        if norm.flat.is_empty() {
            let none = GradSquares {
                squares: None,
                paths: Vec::new(),
                groups,
            };
            return (module, none);
        }
        if fused {
            return self.multi_tensor_step(module, grads, norm, clip);
        }
        let squares = Tensor::cat(norm.squares, 0);
        let grad = match clip {
            None => Tensor::cat(norm.flat, 0),
            // torch.nn.utils.clip_grad_norm_: scale by min(1, max / (‖g‖ + 1e-6)).
            Some(max) if groups == 1 => {
                let total = fixed_order_sum(squares.clone()).sqrt();
                Tensor::cat(norm.flat, 0) * clip_coefficient(total, max)
            }
            // Each group on its own norm: squares are `[parameter, group]`.
            Some(max) => {
                let g = groups;
                let per_group = squares.clone().reshape([norm.layout.len(), g]).sum_dim(0);
                let coefficient = clip_coefficient(per_group.sqrt(), max).reshape([g, 1]);
                let parts = norm
                    .flat
                    .into_iter()
                    .zip(&norm.layout)
                    .map(|(part, &(_, n))| {
                        (part.reshape([g, n / g]) * coefficient.clone()).reshape([n])
                    });
                Tensor::cat(parts.collect(), 0)
            }
        };
        let corrections = self
            .corrections
            .clone()
            .expect("Adam::schedule runs before Adam::step");
        let step_size = corrections.clone().slice(0..1);
        let root_correction = corrections.slice(1..2);
        let (b1, b2) = (self.beta1, self.beta2);
        let (m, v) = self.take_moments(&norm.layout, &grad);
        let m = advance(m, keep, |m| {
            m.mul_scalar(b1) + grad.clone().mul_scalar(1.0 - b1)
        });
        let v = advance(v, keep, |v| {
            v.mul_scalar(b2) + grad.square().mul_scalar(1.0 - b2)
        });
        let denom = (v.clone().sqrt() / root_correction).add_scalar(self.eps);
        let update = m.clone() / denom * step_size;
        self.moments = Some((m, v));
        let mut mapper = AdamMapper {
            grads,
            update,
            offset: 0,
            keep,
        };
        let squares = GradSquares {
            squares: Some(squares),
            paths: norm.paths,
            groups,
        };
        (module.map(&mut mapper), squares)
    }

    /// [`Adam::step`] by the multi-tensor kernels ([`crate::multi_tensor`]): the same
    /// arithmetic in a few launches, parameters and moments updated in their buffers
    /// (whatever `keep` says). `norm` has visited `module` (some gradients) without
    /// computing squares.
    fn multi_tensor_step<M: Module>(
        &mut self,
        module: M,
        grads: &GradientsParams,
        norm: GradNorm,
        clip: Option<f64>,
    ) -> (M, GradSquares) {
        use crate::multi_tensor as mt;
        let groups = self.groups;
        // Held until the step is enqueued: the kernels read their buffers.
        let gradients: Vec<(Tensor<1>, mt::Slot)> =
            norm.flat.into_iter().map(mt::operand).collect();
        let (m, v) = self.take_moments(&norm.layout, &gradients[0].0);
        let mut claim = Claim {
            grads: Some(grads),
            slots: Vec::new(),
        };
        let module = module.map(&mut claim);
        let corrections = self
            .corrections
            .as_ref()
            .expect("Adam::schedule runs before Adam::step");
        let hyper = mt::Hyper {
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            clip,
            groups,
        };
        let grad_slots: Vec<mt::Slot> = gradients.iter().map(|(_, s)| *s).collect();
        let ([m, v], squares) = mt::adam(&claim.slots, &grad_slots, [m, v], corrections, &hyper);
        drop(gradients);
        self.moments = Some((m, v));
        let squares = GradSquares {
            squares: Some(squares),
            paths: norm.paths,
            groups,
        };
        (module, squares)
    }

    /// The flat moments for `layout`, taken out (so the step updates them in place): the
    /// stored ones, or (when parameters got their first gradient) the stored ones
    /// rearranged with zeros for the new parameters.
    fn take_moments(
        &mut self,
        layout: &[(usize, usize)],
        like: &Tensor<1>,
    ) -> (Tensor<1>, Tensor<1>) {
        if self.layout == layout
            && let Some(m) = self.moments.take()
        {
            return m;
        }
        let old = self.per_parameter();
        let pick = |which: usize| {
            let parts: Vec<Tensor<1>> = layout
                .iter()
                .map(|&(i, n)| match old.iter().find(|(j, _, _)| *j == i) {
                    Some((_, m, v)) => [m, v][which].clone(),
                    None => Tensor::zeros([n], &like.device()),
                })
                .collect();
            Tensor::cat(parts, 0)
        };
        self.layout = layout.to_vec();
        (pick(0), pick(1))
    }

    /// The moments split back per parameter: `(traversal index, m, v)`.
    fn per_parameter(&self) -> Vec<(usize, Tensor<1>, Tensor<1>)> {
        let Some((m, v)) = &self.moments else {
            return Vec::new();
        };
        let mut offset = 0;
        self.layout
            .iter()
            .map(|&(i, n)| {
                let part = |t: &Tensor<1>| t.clone().slice(offset..offset + n);
                let out = (i, part(m), part(v));
                offset += n;
                out
            })
            .collect()
    }

    /// The moments as named tensors (`m.<i>`, `v.<i>`, `i` the parameter's traversal
    /// index) for a checkpoint.
    pub fn snapshot(&self) -> Vec<NamedTensor> {
        let mut out = Vec::new();
        for (i, m, v) in self.per_parameter() {
            out.push(named(format!("m.{i}"), m));
            out.push(named(format!("v.{i}"), v));
        }
        out
    }

    /// Restores moments written by [`Adam::snapshot`] onto `device`.
    pub fn restore(
        &mut self,
        steps: u64,
        tensors: &[NamedTensor],
        device: &burn::tensor::Device,
    ) -> Result<(), String> {
        if !tensors.len().is_multiple_of(2) {
            return Err(format!(
                "odd number of Adam moment tensors ({})",
                tensors.len()
            ));
        }
        self.steps = steps;
        let mut moments = Vec::new();
        for pair in tensors.chunks(2) {
            let index: usize = pair[0]
                .path
                .strip_prefix("m.")
                .and_then(|i| i.parse().ok())
                .ok_or_else(|| format!("expected an Adam tensor m.<i>, found {}", pair[0].path))?;
            if pair[1].path != format!("v.{index}") {
                return Err(format!(
                    "expected Adam tensor v.{index}, found {}",
                    pair[1].path
                ));
            }
            let load = |t: &NamedTensor| {
                Tensor::from_data(TensorData::new(t.values.clone(), [t.values.len()]), device)
            };
            moments.push((index, load(&pair[0]), load(&pair[1])));
        }
        moments.sort_by_key(|(i, _, _)| *i);
        self.layout = moments.iter().map(|(i, m, _)| (*i, m.dims()[0])).collect();
        self.moments = if moments.is_empty() {
            None
        } else {
            let (ms, vs): (Vec<_>, Vec<_>) = moments.into_iter().map(|(_, m, v)| (m, v)).unzip();
            Some((Tensor::cat(ms, 0), Tensor::cat(vs, 0)))
        };
        Ok(())
    }
}

/// `torch.nn.utils.clip_grad_norm_`'s scale `min(1, max / (‖g‖ + 1e-6))` for norms `norm`.
fn clip_coefficient<const D: usize>(norm: Tensor<D>, max: f64) -> Tensor<D> {
    norm.add_scalar(1e-6).recip().mul_scalar(max).clamp_max(1.0)
}

/// Squared gradient norms of one [`Adam::step`], one per parameter with a gradient (and
/// per group, `[parameter, group]`, in a grouped optimiser), still on the device; the
/// caller reads them with its other results (one transfer per update).
#[derive(Clone, Debug)]
pub struct GradSquares {
    pub squares: Option<Tensor<1>>,
    /// Each parameter's traversal path (`blocks.3.first.weight`).
    pub paths: Vec<String>,
    /// Parameter groups ([`Adam::groups`]).
    pub groups: usize,
}

impl GradSquares {
    /// Read-back values: one per parameter and group.
    pub fn len(&self) -> usize {
        self.paths.len() * self.groups
    }

    pub fn is_empty(&self) -> bool {
        self.paths.is_empty()
    }

    /// The global norm before clipping (summed in f64) from the read-back `values`, or the
    /// path of the first parameter whose gradient is not finite.
    pub fn norm(&self, values: &[f32]) -> Result<f64, String> {
        let norms = self.group_norms(values).map_err(|(path, _)| path)?;
        Ok(norms.iter().map(|n| n * n).sum::<f64>().sqrt())
    }

    /// Each group's norm before clipping (summed in f64), or the path and group of the
    /// first parameter whose gradient is not finite.
    pub fn group_norms(&self, values: &[f32]) -> Result<Vec<f64>, (String, usize)> {
        let g = self.groups;
        if let Some(i) = values.iter().position(|s| !s.is_finite()) {
            return Err((self.paths[i / g].clone(), i % g));
        }
        let mut sums = vec![0.0f64; g];
        for (i, &s) in values.iter().enumerate() {
            sums[i % g] += s as f64;
        }
        Ok(sums.into_iter().map(f64::sqrt).collect())
    }
}

#[cfg(test)]
impl GradSquares {
    /// [`GradSquares::norm`] read straight from the device (tests; the agent reads the
    /// squares together with its other results).
    pub(crate) fn read_norm(&self) -> Result<f64, String> {
        let squares = self.squares.clone().expect("a step with gradients");
        self.norm(&squares.into_data().try_to_vec().expect("f32 squares"))
    }
}

/// Writes `data` into `slot`'s buffer (in place when burn can, as it can for a tensor
/// nothing else references), or makes the tensor on the first call or a shape change.
/// A captured update graph reads its inputs from the buffers it was recorded with, so
/// this returns whether the data went into the tensor's own buffer: `false` where the
/// tensor was made here or, still referenced elsewhere (burn's `can_mut`, the buffer's
/// reference count), copied to a new one.
pub fn overwrite<const D: usize, K: Basic>(
    slot: &mut Option<Tensor<D, K>>,
    data: TensorData,
    device: &Device,
) -> bool {
    let new = Tensor::<D, K>::from_data(data, device);
    match slot {
        Some(t) if t.dims() == new.dims() => {
            let in_place = t.can_mut();
            t.inplace(|t| assign_into(t, new));
            in_place
        }
        _ => {
            *slot = Some(new);
            false
        }
    }
}

/// `f(state)`; with `keep`, copied back into `state`'s own buffer. State that a recorded
/// update graph replays against (parameters, moments, target critics) must stay in its
/// buffers, and a computed tensor may land in any free one: an elementwise result takes
/// over an input's buffer when it can, and with fusion which input is not tied to the
/// value's meaning. Keeping costs one more pass over the state per step, so eager updates
/// (`keep = false`) let burn reuse buffers as it likes.
pub fn advance<const D: usize>(
    state: Tensor<D>,
    keep: bool,
    f: impl FnOnce(Tensor<D>) -> Tensor<D>,
) -> Tensor<D> {
    match keep {
        true => {
            let value = f(state.clone());
            assign_into(state, value)
        }
        false => f(state),
    }
}

/// `value` copied into `anchor`'s buffer (in place when `anchor` is held only here).
fn assign_into<const D: usize, K: Basic>(
    anchor: Tensor<D, K>,
    value: Tensor<D, K>,
) -> Tensor<D, K> {
    let ranges: [std::ops::Range<usize>; D] = std::array::from_fn(|i| 0..anchor.dims()[i]);
    anchor.slice_assign(ranges, value)
}

/// Collects each gradient's sum of squares (on the device) and its parameter's path, and
/// the flattened gradients with their `(traversal index, length)`.
struct GradNorm<'a> {
    grads: &'a GradientsParams,
    groups: usize,
    squares_kind: Squares,
    path: Vec<String>,
    squares: Vec<Tensor<1>>,
    paths: Vec<String>,
    flat: Vec<Tensor<1>>,
    layout: Vec<(usize, usize)>,
    index: usize,
}

/// How [`GradNorm`] sums each gradient's squares.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Squares {
    /// The sums reach the parameters (clipping is on): in a fixed order
    /// ([`fixed_order_sum`]).
    FixedOrder,
    /// Only reported: burn's one-kernel sum.
    Reported,
    /// Not at all (the multi-tensor kernels sum them).
    Skipped,
}

impl<'a> GradNorm<'a> {
    fn new(grads: &'a GradientsParams, groups: usize, squares_kind: Squares) -> Self {
        Self {
            grads,
            groups,
            squares_kind,
            path: Vec::new(),
            squares: Vec::new(),
            paths: Vec::new(),
            flat: Vec::new(),
            layout: Vec::new(),
            index: 0,
        }
    }
}

impl ModuleVisitor for GradNorm<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let n = g.dims().iter().product::<usize>();
            let k = self.groups;
            let path = self.path.join(".");
            assert_eq!(
                g.dims()[0] % k,
                0,
                "{path}: the first axis must split into {k} groups"
            );
            match (self.squares_kind, k) {
                (Squares::Skipped, _) => {}
                (Squares::FixedOrder, 1) => self.squares.push(fixed_order_sum(g.clone().square())),
                (_, 1) => self.squares.push(g.clone().square().sum()),
                _ => self
                    .squares
                    .push(group_sums(g.clone().reshape([n]).square(), k)),
            }
            self.paths.push(path);
            self.flat.push(g.reshape([n]));
            self.layout.push((self.index, n));
        }
        self.index += 1;
    }
}

/// `‖g‖²` of `module`'s gradients in `grads` (one value, on the device), without a step:
/// the same traversal as [`Adam::step`]'s norm. `None` where no parameter has a gradient.
pub fn gradient_square_sum<M: Module>(module: &M, grads: &GradientsParams) -> Option<Tensor<1>> {
    let mut norm = GradNorm::new(grads, 1, Squares::Reported);
    module.visit(&mut norm);
    (!norm.squares.is_empty()).then(|| Tensor::cat(norm.squares, 0).sum())
}

/// `Σ x` in an order fixed from run to run. burn-cubecl sums a whole tensor in one kernel
/// whose blocks add their partial sums atomically, in whatever order they finish, so on
/// CUDA a gradient's norm, and where clipping engages every parameter after the step,
/// varied in its last bits from run to run (ExORL's and MT80's updates, which clip; D4RL's
/// do not); there the two-stage [`group_sums`] (one thread per output) gives the same bits
/// every time (BENCHMARKS.md, "Kernels per update"). It is slower than the atomic sum at
/// D4RL's shapes, so norms that are only reported keep that one. Other backends keep their
/// one-pass sum, whose order is already fixed.
fn fixed_order_sum<const D: usize>(x: Tensor<D>) -> Tensor<1> {
    match crate::backend::is_cube(&x.device()) {
        true => {
            let n = x.dims().iter().product::<usize>();
            group_sums(x.reshape([n]), 1)
        }
        false => x.sum(),
    }
}

/// The sums of `k` equal consecutive blocks of `x`, in two stages: chunks (the largest
/// divisor of the block length up to 1024), then the chunks' sums per block. Without autotuning, burn-cuda reduces an axis with one
/// thread per output, so one pass over blocks of 2¹⁹ gradients would run on `k` threads
/// (the suspected cause of 4 seeds running D4RL at 3.8 updates/s on an H100, one seed 45;
/// BENCHMARKS.md).
fn group_sums(x: Tensor<1>, k: usize) -> Tensor<1> {
    let m = x.dims()[0] / k;
    assert_eq!(m * k, x.dims()[0], "every parameter splits into its groups");
    let chunk = (1..=m.min(1024))
        .rev()
        .find(|&c| m.is_multiple_of(c))
        .expect("1 divides");
    let partial = x.reshape([k * m / chunk, chunk]).sum_dim(1);
    partial.reshape([k, m / chunk]).sum_dim(1).reshape([k])
}

/// Subtracts each parameter's slice of the flat Adam update.
struct AdamMapper<'a> {
    grads: &'a GradientsParams,
    update: Tensor<1>,
    offset: usize,
    keep: bool,
}

impl ModuleMapper for AdamMapper<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        if self.grads.get::<D>(id).is_none() {
            return Param::from_mapped_value(id, tensor, mapper);
        }
        let shape = tensor.dims();
        let n = shape.iter().product::<usize>();
        let update = self.update.clone().slice(self.offset..self.offset + n);
        self.offset += n;
        let value = advance(tensor.inner(), self.keep, |t| t - update.reshape(shape));
        let value = Tensor::from_inner(value).require_grad();
        Param::from_mapped_value(id, value, mapper)
    }
}

/// Claims each float parameter (with a gradient in `grads`, or every one without `grads`)
/// for the multi-tensor kernels, which write it in place: its buffer, in traversal order.
struct Claim<'a> {
    grads: Option<&'a GradientsParams>,
    slots: Vec<crate::multi_tensor::Slot>,
}

impl ModuleMapper for Claim<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        if let Some(grads) = self.grads
            && grads.get::<D>(id).is_none()
        {
            return Param::from_mapped_value(id, tensor, mapper);
        }
        let tracked = tensor.is_require_grad();
        let (value, slot) = crate::multi_tensor::claim(tensor.inner());
        self.slots.push(slot);
        let value = Tensor::from_inner(value).set_require_grad(tracked);
        Param::from_mapped_value(id, value, mapper)
    }
}

/// The device of `module`'s first float parameter (`None` without one).
fn first_device<M: Module>(module: &M) -> Option<Device> {
    struct First(Option<Device>);
    impl ModuleVisitor for First {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if self.0.is_none() {
                self.0 = Some(param.val().device());
            }
        }
    }
    let mut first = First(None);
    module.visit(&mut first);
    first.0
}

/// Polyak averaging `θ̄ ← (1 − τ) θ̄ + τ θ` (Appendix A.3: τ = 0.005), parameter by
/// parameter in traversal order; `target` and `online` must have the same structure.
pub fn polyak<M: Module>(target: M, online: &M, tau: f64, keep: bool) -> M {
    let mut collect = Collect::default();
    online.visit(&mut collect);
    if let Some(first) = collect.tensors.first()
        && crate::multi_tensor::in_effect(&first.device())
            == crate::implementation::Implementation::Fused
    {
        use crate::multi_tensor as mt;
        // Held until the averaging is enqueued: the kernel reads their buffers.
        let online: Vec<(Tensor<1>, mt::Slot)> =
            collect.tensors.into_iter().map(mt::operand).collect();
        let mut claim = Claim {
            grads: None,
            slots: Vec::new(),
        };
        let target = target.map(&mut claim);
        mt::lerp(&claim.slots, &online, tau);
        return target;
    }
    target.map(&mut Lerp {
        online: collect.tensors.into_iter(),
        tau,
        keep,
    })
}

#[derive(Default)]
struct Collect {
    tensors: Vec<Tensor<1>>,
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let n = t.dims().iter().product::<usize>();
        self.tensors.push(t.inner().reshape([n]));
    }
}

struct Lerp {
    online: std::vec::IntoIter<Tensor<1>>,
    tau: f64,
    keep: bool,
}

impl ModuleMapper for Lerp {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let online = self
            .online
            .next()
            .expect("target and online share a structure");
        param.map(|t| {
            let shape = t.dims();
            let online = online.reshape(shape).to_device(&t.device());
            let tau = self.tau;
            advance(t, self.keep, |t| {
                t.mul_scalar(1.0 - tau) + online.mul_scalar(tau)
            })
        })
    }
}

/// Every float parameter of `module` with its traversal path.
pub fn snapshot<M: Module>(module: &M) -> Vec<NamedTensor> {
    let mut s = Snapshot {
        values: true,
        ..Snapshot::default()
    };
    module.visit(&mut s);
    s.out
}

#[derive(Default)]
struct Snapshot {
    path: Vec<String>,
    out: Vec<NamedTensor>,
    /// Read the values (else paths and shapes only, with no device read).
    values: bool,
}

impl ModuleVisitor for Snapshot {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let path = if self.path.is_empty() {
            format!("param{}", self.out.len())
        } else {
            self.path.join(".")
        };
        let t = param.val();
        self.out.push(match self.values {
            true => named(path, t),
            false => NamedTensor {
                path,
                shape: t.dims().to_vec(),
                values: Vec::new(),
            },
        });
    }
}

fn named<const D: usize>(path: String, t: Tensor<D>) -> NamedTensor {
    let shape = t.dims().to_vec();
    let values = t
        .inner()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensors read back as f32");
    NamedTensor {
        path,
        shape,
        values,
    }
}

/// Replaces every float parameter of `module` by the snapshot's, checking paths and
/// shapes; parameter ids (and so optimiser state) are kept.
pub fn load<M: Module>(module: M, tensors: &[NamedTensor]) -> Result<M, String> {
    // Paths and shapes only: the current values may be unreadable (buffers a refused
    // update-graph recording left failed; see `Agent::record`) and are replaced anyway.
    let mut layout = Snapshot {
        values: false,
        ..Snapshot::default()
    };
    module.visit(&mut layout);
    let expected = layout.out;
    if expected.len() != tensors.len() {
        return Err(format!(
            "checkpoint has {} parameter tensors, the network {}",
            tensors.len(),
            expected.len()
        ));
    }
    for (e, t) in expected.iter().zip(tensors) {
        if e.path != t.path || e.shape != t.shape {
            return Err(format!(
                "checkpoint tensor {} {:?} does not match the network's {} {:?}",
                t.path, t.shape, e.path, e.shape
            ));
        }
    }
    Ok(module.map(&mut Assign {
        tensors: tensors.iter(),
    }))
}

struct Assign<'a> {
    tensors: std::slice::Iter<'a, NamedTensor>,
}

impl ModuleMapper for Assign<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let t = self.tensors.next().expect("checked by load");
        let (id, tensor, mapper) = param.consume();
        let grad = tensor.is_require_grad();
        let shape: [usize; D] = t.shape.clone().try_into().expect("checked by load");
        let mut value =
            Tensor::from_data(TensorData::new(t.values.clone(), shape), &tensor.device());
        if grad {
            value = value.require_grad();
        }
        Param::from_mapped_value(id, value, mapper)
    }
}

/// The path of the first parameter holding a NaN or an infinity, if any.
pub fn first_non_finite<M: Module>(module: &M) -> Option<String> {
    snapshot(module)
        .into_iter()
        .find(|t| t.values.iter().any(|v| !v.is_finite()))
        .map(|t| t.path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use rand::{Rng, SeedableRng};

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
        let v: Vec<f32> = t.into_data().convert::<f32>().try_into_vec().unwrap();
        v.into_iter().map(f64::from).collect()
    }

    /// A one-member dense layer `[1, 2] → [1, 3]` (the optimiser's tests need no more of
    /// the networks, [`crate::nets`], which test against this module).
    #[derive(burn::module::Module, Debug)]
    struct Linear {
        weight: burn::module::Param<Tensor<3>>,
        bias: burn::module::Param<Tensor<3>>,
    }

    impl Linear {
        fn new(rng: &mut impl Rng, device: &Device) -> Self {
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-0.7..0.7)).collect() };
            Self {
                weight: burn::module::Param::from_data(TensorData::new(draw(6), [1, 2, 3]), device),
                bias: burn::module::Param::from_data(TensorData::new(draw(3), [1, 1, 3]), device),
            }
        }

        fn forward(&self, x: Tensor<3>) -> Tensor<3> {
            x.matmul(self.weight.val()) + self.bias.val()
        }
    }

    /// One step of `torch.optim.Adam` after `clip_grad_norm_`, per element in f64.
    struct Reference {
        p: Vec<f64>,
        m: Vec<f64>,
        v: Vec<f64>,
        t: i32,
    }

    impl Reference {
        fn step(&mut self, g: &[f64], lr: f64, clip: f64, eps: f64) {
            let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
            let s = (clip / (norm + 1e-6)).min(1.0);
            self.t += 1;
            let (b1, b2) = (0.9f64, 0.999f64);
            let (c1, c2) = (1.0 - b1.powi(self.t), (1.0 - b2.powi(self.t)).sqrt());
            for (((p, m), v), gi) in self.p.iter_mut().zip(&mut self.m).zip(&mut self.v).zip(g) {
                let gi = gi * s;
                *m = b1 * *m + (1.0 - b1) * gi;
                *v = b2 * *v + (1.0 - b2) * gi * gi;
                *p -= lr / c1 * *m / (v.sqrt() / c2 + eps);
            }
        }
    }

    /// The flat-moment Adam with device-side clipping (what the update runs) equals the
    /// per-element f64 PyTorch formulas over 300 steps of a noisy regression (fresh random
    /// inputs and targets each step, so gradients stay O(1) and clipping engages on some
    /// steps), with the copy-back path of graph warm-ups on every other step; and a snapshot
    /// restored into a fresh optimiser continues identically. Tolerance `1e-6 + 1e-5 |p|`
    /// per parameter at every step (observed: 0.42 of it; 38 of the 300 steps clipped).
    #[test]
    fn adam_matches_the_torch_formulas_and_resumes_from_a_snapshot() {
        let device = Device::flex().autodiff();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut dense = Linear::new(&mut rng, &device);
        let mut draw = |shape: [usize; 3]| {
            let v: Vec<f32> = (0..shape.iter().product())
                .map(|_| rng.random_range(-2.0..2.0))
                .collect();
            Tensor::<3>::from_data(TensorData::new(v, shape), &device)
        };
        let flat = |d: &Linear| -> Vec<f64> {
            let mut p = values(d.weight.val().inner());
            p.extend(values(d.bias.val().inner()));
            p
        };
        let mut reference = Reference {
            p: flat(&dense),
            m: vec![0.0; 9],
            v: vec![0.0; 9],
            t: 0,
        };
        let mut adam = Adam::with_eps(1e-8);
        let (lr, clip, steps) = (0.01, 20.0, 300);
        let (mut resumed, mut clipped, mut worst) = (None, 0, 0.0f64);
        for step in 0..steps {
            let (x, y) = (draw([1, 8, 2]), draw([1, 8, 3]));
            let loss = (dense.forward(x) - y).square().sum().mul_scalar(0.7);
            let grads = GradientsParams::from_grads(loss.backward(), &dense);
            let mut g = values(grads.get::<3>(dense.weight.id).unwrap());
            g.extend(values(grads.get::<3>(dense.bias.id).unwrap()));
            reference.step(&g, lr, clip, 1e-8);
            if step == steps / 2 {
                let mut fresh = Adam::with_eps(1e-8);
                fresh
                    .restore(adam.steps, &adam.snapshot(), &device)
                    .unwrap();
                fresh.schedule(lr, &device);
                resumed = Some(fresh.step(dense.clone(), &grads, Some(clip), false).0);
            }
            adam.schedule(lr, &device);
            let (next, squares) = adam.step(dense, &grads, Some(clip), step % 2 == 1);
            let norm = squares.read_norm().unwrap();
            let want = g.iter().map(|x| x * x).sum::<f64>().sqrt();
            clipped += usize::from(want > clip);
            assert!(
                (norm - want).abs() <= 1e-6 * want,
                "step {step}: norm {norm} vs {want}"
            );
            dense = next;
            for (i, (got, want)) in flat(&dense).iter().zip(&reference.p).enumerate() {
                let err = (got - want).abs();
                worst = worst.max(err / (1e-6 + 1e-5 * want.abs()));
                assert!(
                    err <= 1e-6 + 1e-5 * want.abs(),
                    "step {step} parameter {i}: {got} vs {want}"
                );
            }
            if step == steps / 2 {
                let resumed = resumed.take().unwrap();
                assert_eq!(
                    flat(&resumed),
                    flat(&dense),
                    "restored moments continue exactly"
                );
            }
        }
        eprintln!("worst error / tolerance {worst:.3}, clipped steps {clipped}");
        assert!(
            clipped > 0 && clipped < steps,
            "clipping must engage on some steps and not all ({clipped})"
        );
        assert!(reference.t as usize == steps && adam.steps == steps as u64);
    }
}
