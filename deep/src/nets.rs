//! The networks of Appendix A.2–A.3: residual MLPs with LayerNorm (BroNet layout, as in
//! BRC/RLPD), initialised from the run's own seeded generator so that a seed fixes every
//! weight on every backend.

use burn::module::{Module, Param};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

pub use crate::dense::Precision;

/// `E` independent dense layers `y_e = x_e W_e + b_e` as one batched product (an ensemble
/// of critics, or one layer when `E = 1`): `W` stored `[E, in, out]`, `b` `[E, 1, out]`.
/// Batching the members gives the GPU one larger product instead of `E` small ones, which
/// at D4RL's shapes cannot fill a GPU; each member's arithmetic is unchanged.
#[derive(Module, Debug)]
pub struct Dense {
    pub weight: Param<Tensor<3>>,
    pub bias: Param<Tensor<3>>,
    #[module(skip)]
    pub precision: Precision,
}

impl Dense {
    /// PyTorch's `nn.Linear` initialisation per member: `U(−k, k)`, `k = 1/√in`, for
    /// weights and bias.
    pub fn new(
        members: usize,
        inputs: usize,
        outputs: usize,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let k = 1.0 / (inputs as f64).sqrt();
        let draws = (0..members)
            .map(|_| uniform(inputs, outputs, k, rng))
            .collect();
        Self::from_draws(draws, inputs, outputs, precision, device)
    }

    /// The layer from each member's `(weights, biases)` drawn by [`uniform`].
    fn from_draws(
        draws: Vec<(Vec<f32>, Vec<f32>)>,
        inputs: usize,
        outputs: usize,
        precision: Precision,
        device: &Device,
    ) -> Self {
        let e = draws.len();
        let (w, b): (Vec<Vec<f32>>, Vec<Vec<f32>>) = draws.into_iter().unzip();
        let weight = TensorData::new(w.concat(), [e, inputs, outputs]);
        let bias = TensorData::new(b.concat(), [e, 1, outputs]);
        Self {
            weight: Param::from_data(weight, device),
            bias: Param::from_data(bias, device),
            precision,
        }
    }

    /// The members of `layers`, one after another, as one layer.
    fn stack(layers: Vec<Self>) -> Self {
        let precision = layers[0].precision;
        let (weight, bias) = stacked_pairs(layers.into_iter().map(|l| (l.weight, l.bias)));
        Self {
            weight,
            bias,
            precision,
        }
    }

    /// `[E, B, in] → [E, B, out]`, by the implementation [`crate::dense::select`] set (the
    /// cuBLASLt products on CUDA by default, burn's composed form elsewhere).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        crate::dense::forward(x, self.weight.val(), self.bias.val(), self.precision)
    }
}

/// Two new parameters: the pairs' first and second parts, each concatenated along the
/// member axis.
fn stacked_pairs(
    pairs: impl Iterator<Item = (Param<Tensor<3>>, Param<Tensor<3>>)>,
) -> (Param<Tensor<3>>, Param<Tensor<3>>) {
    let (a, b): (Vec<_>, Vec<_>) = pairs.map(|(a, b)| (a.val(), b.val())).unzip();
    let stacked = |parts| Param::from_tensor(Tensor::cat(parts, 0).detach());
    (stacked(a), stacked(b))
}

/// One member's `U(−k, k)` weights `[in, out]` (row-major) and biases `[out]`.
fn uniform(inputs: usize, outputs: usize, k: f64, rng: &mut impl Rng) -> (Vec<f32>, Vec<f32>) {
    let mut draw = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|_| (rng.random::<f64>() * 2.0 - 1.0) as f32 * k as f32)
            .collect()
    };
    (draw(inputs * outputs), draw(outputs))
}

/// LayerNorm over the last axis with per-member gain and offset `[E, 1, W]` (initialised
/// to 1 and 0): `(x − mean) / √(var + ε) · γ + β`, biased variance, ε = 1e-5: the
/// operations, in order, of burn 0.22's default `layer_norm`, which is what its autodiff
/// and burn-cuda run. (Without autodiff, flex and LibTorch have a one-pass kernel for
/// burn's own LayerNorm, which takes a single gain vector and so cannot serve members;
/// the target critics and acting use these ops instead, at no measured CPU cost.)
#[derive(Module, Debug)]
pub struct LayerNorm {
    pub gamma: Param<Tensor<3>>,
    pub beta: Param<Tensor<3>>,
}

impl LayerNorm {
    pub const EPSILON: f64 = 1e-5;

    fn new(members: usize, width: usize, device: &Device) -> Self {
        Self {
            gamma: Param::from_tensor(Tensor::ones([members, 1, width], device)),
            beta: Param::from_tensor(Tensor::zeros([members, 1, width], device)),
        }
    }

    fn stack(norms: Vec<Self>) -> Self {
        let (gamma, beta) = stacked_pairs(norms.into_iter().map(|n| (n.gamma, n.beta)));
        Self { gamma, beta }
    }

    /// By the implementation [`crate::layer_norm::select`] set (the fused kernels on CUDA
    /// devices of a `cuda` build, the composed form elsewhere, unless another was selected).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        crate::layer_norm::forward(x, self.gamma.val(), self.beta.val(), Self::EPSILON)
    }

    /// `ReLU(self.forward(x))`, in the same kernels when the fused ones are selected.
    pub fn forward_relu(&self, x: Tensor<3>) -> Tensor<3> {
        crate::layer_norm::forward_relu(x, self.gamma.val(), self.beta.val(), Self::EPSILON)
    }
}

/// One residual block `x + LN(Dense(ReLU(LN(Dense(x)))))` (BRC's BroNet block).
#[derive(Module, Debug)]
pub struct ResidualBlock {
    first: Dense,
    first_norm: LayerNorm,
    second: Dense,
    second_norm: LayerNorm,
}

impl ResidualBlock {
    fn stack(blocks: Vec<Self>) -> Self {
        let (mut first, mut first_norm, mut second, mut second_norm) =
            (vec![], vec![], vec![], vec![]);
        for b in blocks {
            first.push(b.first);
            first_norm.push(b.first_norm);
            second.push(b.second);
            second_norm.push(b.second_norm);
        }
        Self {
            first: Dense::stack(first),
            first_norm: LayerNorm::stack(first_norm),
            second: Dense::stack(second),
            second_norm: LayerNorm::stack(second_norm),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.first_norm.forward_relu(self.first.forward(x.clone()));
        x + self.second_norm.forward(self.second.forward(h))
    }
}

/// How an MLP's hidden layers connect.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// Appendix A.2–A.3's network (BroNet, as in BRC/RLPD): `Dense → LN → ReLU`, residual
    /// blocks, an output layer that starts small.
    #[default]
    Residual,
    /// `depth` hidden `Dense → ReLU` layers and the output layer, no LayerNorm, PyTorch's
    /// `nn.Linear` initialisation throughout: the SAC networks of Stable-Baselines3 and
    /// CleanRL (`net_arch = [256, 256]` is width 256, depth 2).
    Plain,
}

impl Layout {
    fn is_residual(&self) -> bool {
        *self == Self::Residual
    }
}

/// Shape of an MLP: `width`-wide hidden layers, `depth` of them in all. Residual (the
/// paper's "512-d × 32 layers"): one input layer, then `(depth − 1)/2` residual blocks of
/// two layers each, rounded down. Plain: `depth` layers one after another.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpShape {
    pub width: usize,
    pub depth: usize,
    /// Omitted in configs (and in the configs runs write) when residual.
    #[serde(default, skip_serializing_if = "Layout::is_residual")]
    pub layout: Layout,
}

impl MlpShape {
    /// The paper's residual network of this width and depth.
    pub const fn residual(width: usize, depth: usize) -> Self {
        Self {
            width,
            depth,
            layout: Layout::Residual,
        }
    }

    /// A plain MLP of `depth` hidden layers of this width.
    pub const fn plain(width: usize, depth: usize) -> Self {
        Self {
            width,
            depth,
            layout: Layout::Plain,
        }
    }

    /// Residual blocks after the input layer (none in a plain MLP).
    pub fn blocks(&self) -> usize {
        match self.layout {
            Layout::Residual => self.depth.saturating_sub(1) / 2,
            Layout::Plain => 0,
        }
    }

    /// The hidden layers that are built: residual `1 + 2·blocks` (an even depth loses
    /// one), plain `depth`.
    pub fn hidden_layers(&self) -> usize {
        match self.layout {
            Layout::Residual => 1 + 2 * self.blocks(),
            Layout::Plain => self.depth.max(1),
        }
    }
}

/// `Dense → LN → ReLU`, residual blocks, then a dense output head (residual layout), or
/// `Dense → ReLU` layers and the head (plain layout); `members` independent networks of
/// that shape evaluated as one batched network (every layer a batched [`Dense`]).
#[derive(Module, Debug)]
pub struct Mlp {
    input: Dense,
    /// `None` in the plain layout (a transparent `Option`: parameter paths stay
    /// `input_norm.gamma` in the residual one).
    input_norm: Option<LayerNorm>,
    blocks: Vec<ResidualBlock>,
    /// The plain layout's layers after the input one (empty when residual).
    hidden: Vec<Dense>,
    output: Dense,
}

impl Mlp {
    /// Every member's output bias set to `bias` (one value per output): a critic that
    /// starts at a chosen prediction (`agent.critic_output_init`). The output weights keep
    /// their small draw, so the start is that prediction up to them.
    pub fn set_output_bias(&mut self, bias: &[f32]) {
        let members = self.output.bias.val().dims()[0];
        let device = self.output.bias.val().device();
        let data = TensorData::new(bias.repeat(members), [members, 1, bias.len()]);
        self.output.bias = Param::from_data(data, &device);
    }

    /// `members` networks from `inputs` to `outputs`. Residual: the output layer starts
    /// small (`U(±1e-3)`) so initial critics and actors sit near their neutral outputs;
    /// plain: `U(±1/√in)` there too, as `nn.Linear`. Member by member, the weights are
    /// drawn layer after layer from `rng`, so member `e`'s initialisation does not
    /// depend on how many members follow it.
    pub fn new(
        members: usize,
        inputs: usize,
        outputs: usize,
        shape: MlpShape,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let w = shape.width;
        let plain = shape.layout == Layout::Plain;
        let inner = if plain {
            shape.hidden_layers() - 1
        } else {
            2 * shape.blocks()
        };
        let output_k = if plain { 1.0 / (w as f64).sqrt() } else { 1e-3 };
        // (inputs, outputs, k) of every dense layer, in order.
        let mut layers = vec![(inputs, w, 1.0 / (inputs as f64).sqrt())];
        layers.extend((0..inner).map(|_| (w, w, 1.0 / (w as f64).sqrt())));
        layers.push((w, outputs, output_k));
        let mut draws: Vec<Vec<_>> = layers.iter().map(|_| Vec::with_capacity(members)).collect();
        for _ in 0..members {
            for (d, &(i, o, k)) in draws.iter_mut().zip(&layers) {
                d.push(uniform(i, o, k, rng));
            }
        }
        let mut dense = draws
            .into_iter()
            .zip(&layers)
            .map(|(d, &(i, o, _))| Dense::from_draws(d, i, o, precision, device));
        let mut next = || dense.next().expect("one draw per layer");
        let norm = || LayerNorm::new(members, w, device);
        let input = next();
        if plain {
            let hidden = (0..inner).map(|_| next()).collect();
            return Self {
                input,
                input_norm: None,
                blocks: vec![],
                hidden,
                output: next(),
            };
        }
        let blocks = (0..shape.blocks())
            .map(|_| ResidualBlock {
                first: next(),
                first_norm: norm(),
                second: next(),
                second_norm: norm(),
            })
            .collect();
        Self {
            input,
            input_norm: Some(norm()),
            blocks,
            hidden: vec![],
            output: next(),
        }
    }

    /// The members of `nets` (of one shape), one network after another, as one network
    /// (a population of seeds: seed `g`'s members are the `g`-th block).
    pub fn stack(nets: Vec<Self>) -> Self {
        assert!(!nets.is_empty(), "stacking needs at least one network");
        let (depth, plain) = (nets[0].blocks.len(), nets[0].hidden.len());
        let normed = nets[0].input_norm.is_some();
        let (mut input, mut input_norm, mut output) = (vec![], vec![], vec![]);
        let mut blocks: Vec<Vec<ResidualBlock>> = (0..depth).map(|_| vec![]).collect();
        let mut hidden: Vec<Vec<Dense>> = (0..plain).map(|_| vec![]).collect();
        for net in nets {
            assert!(
                net.blocks.len() == depth
                    && net.hidden.len() == plain
                    && net.input_norm.is_some() == normed,
                "stacked networks share a shape"
            );
            input.push(net.input);
            input_norm.extend(net.input_norm);
            output.push(net.output);
            for (all, block) in blocks.iter_mut().zip(net.blocks) {
                all.push(block);
            }
            for (all, layer) in hidden.iter_mut().zip(net.hidden) {
                all.push(layer);
            }
        }
        Self {
            input: Dense::stack(input),
            input_norm: normed.then(|| LayerNorm::stack(input_norm)),
            blocks: blocks.into_iter().map(ResidualBlock::stack).collect(),
            hidden: hidden.into_iter().map(Dense::stack).collect(),
            output: Dense::stack(output),
        }
    }

    /// The number of member networks.
    pub fn members(&self) -> usize {
        self.input.weight.dims()[0]
    }

    /// `[E, B, in] → [E, B, out]`: member `e` on rows `x[e]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.input.forward(x);
        let mut h = match &self.input_norm {
            Some(norm) => norm.forward_relu(h),
            None => relu(h),
        };
        for block in &self.blocks {
            h = block.forward(h);
        }
        for layer in &self.hidden {
            h = relu(layer.forward(h));
        }
        self.output.forward(h)
    }

    /// `[G·B, in] → [G·B, out]` for a `G`-member network, the `g`-th block of rows through
    /// member `g` (the actor: one member, or one per seed of a population).
    pub fn forward_rows(&self, x: Tensor<2>) -> Tensor<2> {
        let out = self.forward_grouped(x, self.members());
        let [g, b, k] = out.dims();
        out.reshape([g * b, k])
    }

    /// `[B, in] → [E, B, out]`: every member on the same rows.
    pub fn forward_shared(&self, x: Tensor<2>) -> Tensor<3> {
        let [b, i] = x.dims();
        self.forward(x.unsqueeze_dim::<3>(0).expand([self.members(), b, i]))
    }

    /// `[G·B, in] → [G·C, B, out]` for a network of `G·C` members: the `g`-th block of `B`
    /// rows goes to members `g·C … g·C + C − 1` (a population of `G` seeds, each with a
    /// `C`-member ensemble on its own batch). `G = 1` is [`Self::forward_shared`].
    pub fn forward_grouped(&self, x: Tensor<2>, groups: usize) -> Tensor<3> {
        if groups == 1 {
            return self.forward_shared(x);
        }
        let [rows, i] = x.dims();
        let (b, c) = (rows / groups, self.members() / groups);
        assert_eq!(b * groups, rows, "rows split evenly into groups");
        assert_eq!(
            c * groups,
            self.members(),
            "members split evenly into groups"
        );
        let x = x.reshape([groups, 1, b, i]).expand([groups, c, b, i]);
        self.forward(x.reshape([groups * c, b, i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::GradientsParams;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().convert::<f32>().try_into_vec().unwrap()
    }

    /// An `e`-member network of 8×5 residual MLPs and, drawn from the same seed, `e`
    /// one-member networks in turn; with the generator as the second draw left it.
    fn batched_and_separate(
        e: usize,
        inputs: usize,
        outputs: usize,
        seed: u64,
        device: &Device,
    ) -> (Mlp, Vec<Mlp>, ChaCha8Rng) {
        let shape = MlpShape::residual(8, 5);
        let net = |members, rng: &mut ChaCha8Rng| {
            Mlp::new(members, inputs, outputs, shape, Precision::F32, rng, device)
        };
        let batched = net(e, &mut ChaCha8Rng::seed_from_u64(seed));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let separate = (0..e).map(|_| net(1, &mut rng)).collect();
        (batched, separate, rng)
    }

    /// A batched ensemble is its members side by side: drawn from one generator, member
    /// `e` of a 3-member network has the weights of the `e`-th of three one-member
    /// networks drawn in turn, the same outputs on the same rows, and the same gradients,
    /// w.r.t. parameters and the shared input (to 1e-6 relative: only the products'
    /// summation order may differ).
    #[test]
    fn a_batched_ensemble_equals_its_members_run_separately() {
        let device = Device::flex().autodiff();
        let (e, inputs, outputs, rows) = (3, 4, 2, 5);
        let (batched, single, _) = batched_and_separate(e, inputs, outputs, 7, &device);
        let x: Vec<f32> = (0..rows * inputs)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let x = Tensor::<2>::from_data(TensorData::new(x, [rows, inputs]), &device).require_grad();
        // A loss that weighs members differently, so each gets its own gradient.
        let weights = |m: usize| (1..=m).map(|w| w as f32).collect::<Vec<_>>();
        let w = Tensor::<3>::from_data(TensorData::new(weights(e), [e, 1, 1]), &device);
        let out = batched.forward_shared(x.clone());
        let raw = (out.clone() * w).square().sum().backward();
        // The shared input's gradient sums the members' (the actor's gradient through the
        // critics' action input).
        let input_grad = values(x.grad(&raw).unwrap());
        let mut summed = vec![0.0f32; input_grad.len()];
        let grads = GradientsParams::from_grads(raw, &batched);
        let close = |a: &[f32], b: &[f32], what: &str| {
            assert_eq!(a.len(), b.len(), "{what}");
            for (i, (u, v)) in a.iter().zip(b).enumerate() {
                assert!(
                    (u - v).abs() <= 1e-6 * (1.0 + v.abs()),
                    "{what}[{i}]: {u} vs {v}"
                );
            }
        };
        let member = |t: Tensor<3>, m: usize| values(t.narrow(0, m, 1));
        for (m, net) in single.iter().enumerate() {
            let o = net.forward_shared(x.clone());
            close(
                &member(out.clone().inner(), m),
                &values(o.clone().inner()),
                "output",
            );
            let raw = (o * (m + 1) as f64).square().sum().backward();
            for (s, g) in summed.iter_mut().zip(values(x.grad(&raw).unwrap())) {
                *s += g;
            }
            let g = GradientsParams::from_grads(raw, net);
            let pairs = [
                (&batched.input.weight, &net.input.weight),
                (
                    &batched.blocks[1].second.weight,
                    &net.blocks[1].second.weight,
                ),
                (&batched.output.bias, &net.output.bias),
            ];
            for (b, s) in pairs {
                close(
                    &member(b.val().inner(), m),
                    &values(s.val().inner()),
                    "weight",
                );
                let (gb, gs) = (grads.get::<3>(b.id).unwrap(), g.get::<3>(s.id).unwrap());
                close(&member(gb, m), &values(gs), "gradient");
            }
            let (gb, gs) = (
                grads
                    .get::<3>(batched.blocks[0].first_norm.gamma.id)
                    .unwrap(),
                g.get::<3>(net.blocks[0].first_norm.gamma.id).unwrap(),
            );
            close(&member(gb, m), &values(gs), "LayerNorm gain gradient");
        }
        close(&input_grad, &summed, "input gradient");
        assert!(
            input_grad.iter().any(|g| g.abs() > 1e-6),
            "a vacuous input gradient"
        );
        assert_eq!(batched.valid().members(), e);
    }

    /// The initialisation order, pinned to the generator itself rather than to the code
    /// under test: member after member; in each, layer after layer (input, each block's
    /// two, output), weights (row-major `[in, out]`) before biases, `U(±1/√in)` except the
    /// output layer's `U(±1e-3)` (the order of the earlier per-member layout, so a seed
    /// still gives the same initial networks).
    #[test]
    fn members_are_drawn_one_after_another_weights_before_biases() {
        use rand::Rng;
        let device = Device::flex();
        let shape = MlpShape::residual(3, 3);
        let net = Mlp::new(
            2,
            2,
            1,
            shape,
            Precision::F32,
            &mut ChaCha8Rng::seed_from_u64(5),
            &device,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut draw = |n: usize, k: f64| -> Vec<f32> {
            (0..n)
                .map(|_| (rng.random::<f64>() * 2.0 - 1.0) as f32 * k as f32)
                .collect()
        };
        let (k_in, k_hidden) = (1.0 / 2f64.sqrt(), 1.0 / 3f64.sqrt());
        let mut input_weight = Vec::new();
        let mut output_bias = Vec::new();
        for _ in 0..2 {
            input_weight.extend(draw(6, k_in));
            draw(3, k_in);
            for _ in 0..2 {
                draw(9 + 3, k_hidden);
            }
            draw(3, 1e-3);
            output_bias.extend(draw(1, 1e-3));
        }
        assert_eq!(values(net.input.weight.val()), input_weight);
        assert_eq!(values(net.output.bias.val()), output_bias);
    }

    /// The plain layout (SB3's `net_arch = [w, w]`): layers drawn input, hidden, output,
    /// every one `U(±1/√in)` (`nn.Linear`), no LayerNorm parameters; its forward pass is
    /// `relu(relu(x W₀ + b₀) W₁ + b₁) W₂ + b₂`, computed here by hand in f64; two
    /// one-member networks stacked give the two-member one.
    #[test]
    fn a_plain_mlp_is_dense_relu_layers_with_linear_init() {
        use rand::Rng;
        let device = Device::flex();
        let shape = MlpShape::plain(3, 2);
        assert_eq!((shape.hidden_layers(), shape.blocks()), (2, 0));
        let net = |members, seed| {
            Mlp::new(
                members,
                2,
                1,
                shape,
                Precision::F32,
                &mut ChaCha8Rng::seed_from_u64(seed),
                &device,
            )
        };
        let plain = net(1, 9);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut draw = |n: usize, k: f64| -> Vec<f32> {
            (0..n)
                .map(|_| (rng.random::<f64>() * 2.0 - 1.0) as f32 * k as f32)
                .collect()
        };
        let (k_in, k_hidden) = (1.0 / 2f64.sqrt(), 1.0 / 3f64.sqrt());
        let layers = [
            (draw(6, k_in), draw(3, k_in)),
            (draw(9, k_hidden), draw(3, k_hidden)),
            (draw(3, k_hidden), draw(1, k_hidden)),
        ];
        assert_eq!(values(plain.input.weight.val()), layers[0].0);
        assert_eq!(values(plain.hidden[0].weight.val()), layers[1].0);
        assert_eq!(values(plain.output.bias.val()), layers[2].1);
        assert!(plain.input_norm.is_none() && plain.blocks.is_empty());
        let paths: Vec<String> = crate::params::snapshot(&plain)
            .into_iter()
            .map(|t| t.path)
            .collect();
        assert_eq!(
            paths,
            [
                "input.weight",
                "input.bias",
                "hidden.0.weight",
                "hidden.0.bias",
                "output.weight",
                "output.bias"
            ]
        );

        let x = [[0.3f32, -1.2], [2.0, 0.5]];
        let got = values(plain.forward_shared(Tensor::from_data(
            TensorData::new(x.concat(), [2, 2]),
            &device,
        )));
        for (row, got) in x.iter().zip(got) {
            let mut h: Vec<f64> = row.iter().map(|&v| v as f64).collect();
            for (i, (w, b)) in layers.iter().enumerate() {
                let outs = b.len();
                h = (0..outs)
                    .map(|o| {
                        let z = b[o] as f64
                            + h.iter()
                                .enumerate()
                                .map(|(j, v)| v * w[j * outs + o] as f64)
                                .sum::<f64>();
                        if i + 1 < layers.len() { z.max(0.0) } else { z }
                    })
                    .collect();
            }
            assert!((got as f64 - h[0]).abs() < 1e-5, "{got} vs {}", h[0]);
        }

        let stacked = Mlp::stack(vec![net(1, 9), net(1, 10)]);
        assert_eq!(stacked.members(), 2);
        assert_eq!(
            values(stacked.hidden[0].weight.val().narrow(0, 1, 1)),
            values(net(1, 10).hidden[0].weight.val())
        );
    }

    /// A config's `layout` key: `plain` is read, and residual (the default) is neither
    /// required nor written, so configs and runs from before the key read and write as
    /// they did.
    #[test]
    fn layout_is_read_and_only_plain_is_written() {
        #[derive(serde::Deserialize, serde::Serialize)]
        struct Holder {
            shape: MlpShape,
        }
        let plain: Holder =
            toml::from_str("shape = { width = 256, depth = 2, layout = \"plain\" }").unwrap();
        assert_eq!(plain.shape, MlpShape::plain(256, 2));
        let residual: Holder = toml::from_str("shape = { width = 64, depth = 3 }").unwrap();
        assert_eq!(residual.shape, MlpShape::residual(64, 3));
        let written = toml::to_string(&residual).unwrap();
        assert!(!written.contains("layout"), "{written}");
        assert!(
            toml::to_string(&plain)
                .unwrap()
                .contains("layout = \"plain\"")
        );
        assert!(
            toml::from_str::<Holder>("shape = { width = 4, depth = 2, layout = \"dense\" }")
                .is_err()
        );
    }

    /// The unbatched ensemble layout (one module per member), as the reference.
    #[derive(Module, Debug)]
    struct Separate {
        members: Vec<Mlp>,
    }

    /// Trained side by side for 300 Adam steps with gradient clipping on the joint norm (as
    /// the agent clips its critic ensemble), a batched 2-member network and two one-member
    /// networks stay together: every parameter within `1e-5 + 1e-4 |p|` at every step
    /// (observed: at most 0.007 of it; the norm is clipped on 200 of the 300 steps).
    #[test]
    fn a_batched_ensemble_trains_as_its_members_do() {
        use crate::params::{Adam, snapshot};
        use rand::Rng;
        let device = Device::flex().autodiff();
        let (e, inputs, outputs, rows) = (2, 4, 3, 16);
        let (mut batched, members, mut rng) = batched_and_separate(e, inputs, outputs, 3, &device);
        let mut separate = Separate { members };
        let (mut adam_b, mut adam_s) = (Adam::with_eps(1e-8), Adam::with_eps(1e-8));
        let (mut worst, mut clipped) = (0.0f64, 0);
        for step in 0..300 {
            let mut draw = |shape: [usize; 3]| {
                let v: Vec<f32> = (0..shape.iter().product())
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                Tensor::<3>::from_data(TensorData::new(v, shape), &device)
            };
            let x = draw([1, rows, inputs]).reshape([rows, inputs]);
            let y = draw([e, rows, outputs]).mul_scalar(3.0);
            let loss = (batched.forward_shared(x.clone()) - y.clone())
                .square()
                .sum();
            let grads_b = GradientsParams::from_grads(loss.backward(), &batched);
            let loss = separate
                .members
                .iter()
                .enumerate()
                .map(|(m, net)| {
                    (net.forward_shared(x.clone()) - y.clone().narrow(0, m, 1))
                        .square()
                        .sum()
                })
                .reduce(|a, b| a + b)
                .unwrap();
            let grads_s = GradientsParams::from_grads(loss.backward(), &separate);
            adam_b.schedule(1e-3, &device);
            adam_s.schedule(1e-3, &device);
            let (next_b, squares) = adam_b.step(batched, &grads_b, Some(120.0), false);
            clipped += usize::from(squares.read_norm().unwrap() > 120.0);
            batched = next_b;
            separate = adam_s.step(separate, &grads_s, Some(120.0), false).0;
            // Parameter order: the batched network's tensors, and each member's in turn.
            let b = snapshot(&batched);
            let per_member: Vec<_> = separate.members.iter().map(snapshot).collect();
            for (i, t) in b.iter().enumerate() {
                let size = t.values.len() / e;
                for (m, member) in per_member.iter().enumerate() {
                    let want = &member[i].values;
                    for (got, want) in t.values[m * size..(m + 1) * size].iter().zip(want) {
                        let (got, want) = (f64::from(*got), f64::from(*want));
                        let err = (got - want).abs() / (1e-5 + 1e-4 * want.abs());
                        worst = worst.max(err);
                        assert!(
                            err <= 1.0,
                            "step {step}, {} member {m}: {got} vs {want}",
                            t.path
                        );
                    }
                }
            }
        }
        eprintln!("worst error / tolerance {worst:.3}, clipped steps {clipped}");
        assert!(
            clipped > 0 && clipped < 300,
            "clipping engaged on {clipped} of 300 steps"
        );
    }
}
