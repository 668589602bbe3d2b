//! The tanh-squashed Gaussian actor of SAC (Haarnoja et al. 2018), as used by RLPD and the
//! paper (Appendix A.2–A.3).

use crate::nets::{Mlp, MlpShape, Precision};
use burn::module::Module;
use burn::tensor::activation::softplus;
use burn::tensor::{Device, Tensor};
use rand::Rng;

/// `log σ` is squashed into `[LOG_STD_MIN, LOG_STD_MAX]` (the CleanRL/RLPD bounds).
pub const LOG_STD_MIN: f64 = -5.0;
pub const LOG_STD_MAX: f64 = 2.0;

/// `π(a|s) = tanh(N(μ(s), σ(s)²))`; the network (a one-member [`Mlp`]) outputs
/// `(μ, raw log σ)`.
#[derive(Module, Debug)]
pub struct Actor {
    net: Mlp,
}

/// A reparameterised draw: the action in `(−1, 1)^A` and `log π(a|s)` per row.
#[derive(Clone, Debug)]
pub struct Sample {
    pub action: Tensor<2>,
    pub log_prob: Tensor<1>,
}

impl Actor {
    pub fn new(
        inputs: usize,
        action_dim: usize,
        shape: MlpShape,
        precision: Precision,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            net: Mlp::new(1, inputs, 2 * action_dim, shape, precision, rng, device),
        }
    }

    /// The seeds' actors as one population actor (seed `g` acts on the `g`-th block of
    /// rows).
    pub fn stack(actors: Vec<Self>) -> Self {
        Self {
            net: Mlp::stack(actors.into_iter().map(|a| a.net).collect()),
        }
    }

    /// `(μ, log σ)`, each `[B, A]`.
    pub fn distribution(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let out = self.net.forward_rows(x);
        let a = out.dims()[1] / 2;
        let mean = out.clone().narrow(1, 0, a);
        let raw = out.narrow(1, a, a).tanh();
        let log_std = raw
            .add_scalar(1.0)
            .mul_scalar(0.5 * (LOG_STD_MAX - LOG_STD_MIN))
            + LOG_STD_MIN;
        (mean, log_std)
    }

    /// `a = tanh(μ + σ ε)` for standard-normal `noise` ε `[B, A]`, with
    /// `log π(a|s) = Σ_i [log N(u_i; μ_i, σ_i) − log(1 − tanh(u_i)²)]`, the Jacobian term
    /// in the stable form `2(log 2 − u − softplus(−2u))`. With an action `mask` `[B, A]`
    /// of 0/1 (a multitask agent's padded dimensions, Appendix A / TD-MPC2), masked
    /// dimensions are 0 in the action and carry no log-probability, so they get no gradient.
    pub fn sample(&self, x: Tensor<2>, noise: Tensor<2>, mask: Option<&Tensor<2>>) -> Sample {
        let (mean, log_std) = self.distribution(x);
        let u = mean + log_std.clone().exp() * noise.clone();
        let gauss =
            noise.square().mul_scalar(-0.5) - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let jacobian = (u.clone().neg().add_scalar(std::f64::consts::LN_2)
            - softplus(u.clone().mul_scalar(-2.0), 1.0))
        .mul_scalar(2.0);
        let (per_dim, action) = match mask {
            Some(m) => ((gauss - jacobian) * m.clone(), u.tanh() * m.clone()),
            None => (gauss - jacobian, u.tanh()),
        };
        Sample {
            action,
            log_prob: per_dim.sum_dim(1).squeeze_dim::<1>(1),
        }
    }

    /// The deterministic evaluation action `tanh(μ(s))`, masked like [`Actor::sample`].
    pub fn mode(&self, x: Tensor<2>, mask: Option<&Tensor<2>>) -> Tensor<2> {
        let a = self.distribution(x).0.tanh();
        match mask {
            Some(m) => a * m.clone(),
            None => a,
        }
    }
}
