//! The networks of Appendix A.2–A.3: residual MLPs with LayerNorm (BroNet layout, as in
//! BRC/RLPD), initialised from the run's own seeded generator so that a seed fixes every
//! weight on every backend.

use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, FloatDType, Tensor, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Number format of the dense layers' matrix products. Appendix A.2 trains with a bf16
/// forward pass: with `bf16`, inputs, weights and biases are rounded to bf16 for the
/// product (tensor cores) and the result is returned in f32; parameters, LayerNorm,
/// heads, losses and the optimiser stay f32 (mixed precision, as `torch.autocast`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    F32,
    Bf16,
}

/// A dense layer `y = x W + b`, `W` stored `[in, out]` (burn's layout).
#[derive(Module, Debug)]
pub struct Dense {
    pub weight: Param<Tensor<2>>,
    pub bias: Param<Tensor<1>>,
    #[module(skip)]
    pub precision: Precision,
}

impl Dense {
    /// PyTorch's `nn.Linear` initialisation: `U(−k, k)`, `k = 1/√in`, for weights and bias.
    pub fn new(
        inputs: usize,
        outputs: usize,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let k = 1.0 / (inputs as f64).sqrt();
        Self::uniform(inputs, outputs, k, precision, rng, device)
    }

    /// `U(−k, k)` weights and biases (a small `k` for output layers).
    pub fn uniform(
        inputs: usize,
        outputs: usize,
        k: f64,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let mut draw = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| (rng.random::<f64>() * 2.0 - 1.0) as f32 * k as f32)
                .collect()
        };
        let weight = TensorData::new(draw(inputs * outputs), [inputs, outputs]);
        let bias = TensorData::new(draw(outputs), [outputs]);
        Self {
            weight: Param::from_data(weight, device),
            bias: Param::from_data(bias, device),
            precision,
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        use burn::tensor::module::linear;
        let (w, b) = (self.weight.val(), self.bias.val());
        match self.precision {
            Precision::F32 => linear(x, w, Some(b)),
            Precision::Bf16 => {
                let bf = FloatDType::BF16;
                linear(x.cast(bf), w.cast(bf), Some(b.cast(bf))).cast(FloatDType::F32)
            }
        }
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
    fn new(width: usize, precision: Precision, rng: &mut impl Rng, device: &Device) -> Self {
        Self {
            first: Dense::new(width, width, precision, rng, device),
            first_norm: LayerNormConfig::new(width).init(device),
            second: Dense::new(width, width, precision, rng, device),
            second_norm: LayerNormConfig::new(width).init(device),
        }
    }

    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let h = relu(self.first_norm.forward(self.first.forward(x.clone())));
        x + self.second_norm.forward(self.second.forward(h))
    }
}

/// Shape of a residual MLP: `width`-wide hidden layers, `depth` of them in all (the
/// paper's "512-d × 32 layers": one input layer, then `(depth − 1)/2` residual blocks of
/// two layers each, rounded down).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MlpShape {
    pub width: usize,
    pub depth: usize,
}

impl MlpShape {
    /// Residual blocks after the input layer.
    pub fn blocks(&self) -> usize {
        self.depth.saturating_sub(1) / 2
    }
}

/// `Dense → LN → ReLU`, residual blocks, then a dense output head.
#[derive(Module, Debug)]
pub struct ResidualMlp {
    input: Dense,
    input_norm: LayerNorm,
    blocks: Vec<ResidualBlock>,
    output: Dense,
}

impl ResidualMlp {
    /// A network from `inputs` to `outputs`; the output layer starts small
    /// (`U(±1e-3)`-scaled) so initial critics and actors sit near their neutral outputs.
    pub fn new(
        inputs: usize,
        outputs: usize,
        shape: MlpShape,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let input = Dense::new(inputs, shape.width, precision, rng, device);
        let blocks = (0..shape.blocks())
            .map(|_| ResidualBlock::new(shape.width, precision, rng, device))
            .collect();
        let output = Dense::uniform(shape.width, outputs, 1e-3, precision, rng, device);
        Self {
            input,
            input_norm: LayerNormConfig::new(shape.width).init(device),
            blocks,
            output,
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = relu(self.input_norm.forward(self.input.forward(x)));
        for block in &self.blocks {
            h = block.forward(h);
        }
        self.output.forward(h)
    }
}
