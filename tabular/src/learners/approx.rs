//! Function approximators mapping `(s, a)` to a rule's raw outputs: a table, a linear
//! map of fixed random features, and a one-hidden-layer tanh MLP on the same features.
//! All keep their parameters in one flat vector (so target copies are a Polyak lerp).

use nalgebra::{DMatrix, DMatrixViewMut, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which approximator, as written in configs.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Approximation {
    /// One parameter vector per `(s, a)`.
    Tabular,
    /// `W φ(s, a) + b` with `features`-dimensional Gaussian random features.
    Linear { features: usize },
    /// `W₂ tanh(W₁ φ(s, a) + b₁) + b₂`.
    Mlp { features: usize, hidden: usize },
}

/// A differentiable map from `(s, a)` to `outputs` raw values.
pub trait Approximator: Send {
    /// Writes the raw outputs for `(s, a)` into `out`.
    fn forward(&self, s: usize, a: usize, out: &mut [f64]);
    /// One SGD step `θ ← θ − lr · ∂L/∂θ` given `∂L/∂out` at `(s, a)`.
    fn backward(&mut self, s: usize, a: usize, grad_out: &[f64], lr: f64);
    fn params(&self) -> &[f64];
    fn params_mut(&mut self) -> &mut [f64];
    fn boxed_clone(&self) -> Box<dyn Approximator>;
}

/// Builds an approximator for `states × actions` inputs and `outputs` outputs, with
/// every `(s, a)` initially mapped to `init` (for the table; the others start from
/// small random weights with output bias `init`).
pub fn build(
    kind: Approximation,
    states: usize,
    actions: usize,
    init: &[f64],
    seed: u64,
) -> Box<dyn Approximator> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match kind {
        Approximation::Tabular => Box::new(Table {
            k: init.len(),
            m: actions,
            theta: init.repeat(states * actions),
        }),
        Approximation::Linear { features } => {
            let phi = Features::random(states * actions, features, &mut rng);
            let mut theta = vec![0.0; features * init.len()];
            theta.extend_from_slice(init);
            Box::new(Linear {
                phi,
                m: actions,
                k: init.len(),
                theta,
            })
        }
        Approximation::Mlp { features, hidden } => {
            let phi = Features::random(states * actions, features, &mut rng);
            let k = init.len();
            let mut theta = Vec::with_capacity(hidden * features + hidden + k * hidden + k);
            let s1 = 1.0 / (features as f64).sqrt();
            theta.extend((0..hidden * features).map(|_| s1 * gaussian(&mut rng)));
            theta.extend(std::iter::repeat_n(0.0, hidden));
            theta
                .extend((0..k * hidden).map(|_| 0.1 / (hidden as f64).sqrt() * gaussian(&mut rng)));
            theta.extend_from_slice(init);
            Box::new(Mlp {
                phi,
                m: actions,
                k,
                hidden,
                theta,
            })
        }
    }
}

/// Bytes [`build`] allocates for `kind` (its features and parameters, as laid out
/// there), `None` where the size overflows: configs check it before building.
pub fn bytes(kind: Approximation, states: usize, actions: usize, outputs: usize) -> Option<u128> {
    use crate::memory::product;
    let sum = |terms: &[Option<u128>]| {
        terms
            .iter()
            .try_fold(0u128, |acc, t| acc.checked_add((*t)?))
    };
    match kind {
        Approximation::Tabular => product(&[states, actions, outputs, 8]),
        Approximation::Linear { features } => sum(&[
            product(&[states, actions, features, 8]),
            product(&[features, outputs, 8]),
            product(&[outputs, 8]),
        ]),
        Approximation::Mlp { features, hidden } => sum(&[
            product(&[states, actions, features, 8]),
            product(&[hidden, features, 8]),
            product(&[outputs, hidden, 8]),
            product(&[hidden, 8]),
            product(&[outputs, 8]),
        ]),
    }
}

fn gaussian(rng: &mut impl Rng) -> f64 {
    // Box–Muller; one of the pair is enough here.
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

#[derive(Clone)]
struct Table {
    k: usize,
    m: usize,
    theta: Vec<f64>,
}

impl Approximator for Table {
    fn forward(&self, s: usize, a: usize, out: &mut [f64]) {
        let i = (s * self.m + a) * self.k;
        out.copy_from_slice(&self.theta[i..i + self.k]);
    }
    fn backward(&mut self, s: usize, a: usize, grad_out: &[f64], lr: f64) {
        let i = (s * self.m + a) * self.k;
        for (t, g) in self.theta[i..i + self.k].iter_mut().zip(grad_out) {
            *t -= lr * g;
        }
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.theta
    }
    fn boxed_clone(&self) -> Box<dyn Approximator> {
        Box::new(self.clone())
    }
}

/// Fixed features `φ(s, a)`, rows of an `(n·m) × d` Gaussian matrix scaled by `1/√d`.
#[derive(Clone)]
struct Features(DMatrix<f64>);

impl Features {
    fn random(inputs: usize, d: usize, rng: &mut impl Rng) -> Self {
        let scale = 1.0 / (d as f64).sqrt();
        Self(DMatrix::from_fn(inputs, d, |_, _| scale * gaussian(rng)))
    }
    fn row(&self, i: usize) -> DVector<f64> {
        self.0.row(i).transpose()
    }
}

/// `out = W φ + b`, `θ = [W (k×d, column-major), b]`.
#[derive(Clone)]
struct Linear {
    phi: Features,
    m: usize,
    k: usize,
    theta: Vec<f64>,
}

impl Approximator for Linear {
    fn forward(&self, s: usize, a: usize, out: &mut [f64]) {
        let phi = self.phi.row(s * self.m + a);
        let d = phi.len();
        let w = nalgebra::DMatrixView::from_slice(&self.theta[..self.k * d], self.k, d);
        let y = w * phi;
        for (o, (yi, bi)) in out.iter_mut().zip(y.iter().zip(&self.theta[self.k * d..])) {
            *o = yi + bi;
        }
    }
    fn backward(&mut self, s: usize, a: usize, grad_out: &[f64], lr: f64) {
        let phi = self.phi.row(s * self.m + a);
        let (k, d) = (self.k, phi.len());
        let g = DVector::from_column_slice(grad_out);
        DMatrixViewMut::from_slice(&mut self.theta[..k * d], k, d).ger(-lr, &g, &phi, 1.0);
        for (b, g) in self.theta[k * d..].iter_mut().zip(grad_out) {
            *b -= lr * g;
        }
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.theta
    }
    fn boxed_clone(&self) -> Box<dyn Approximator> {
        Box::new(self.clone())
    }
}

/// `out = W₂ tanh(W₁ φ + b₁) + b₂`, `θ = [W₁ (h×d), b₁, W₂ (k×h), b₂]` column-major.
#[derive(Clone)]
struct Mlp {
    phi: Features,
    m: usize,
    k: usize,
    hidden: usize,
    theta: Vec<f64>,
}

impl Mlp {
    fn hidden_layer(&self, phi: &DVector<f64>) -> DVector<f64> {
        let (h, d) = (self.hidden, phi.len());
        let w1 = nalgebra::DMatrixView::from_slice(&self.theta[..h * d], h, d);
        let b1 = DVector::from_column_slice(&self.theta[h * d..h * d + h]);
        (w1 * phi + b1).map(f64::tanh)
    }
}

impl Approximator for Mlp {
    fn forward(&self, s: usize, a: usize, out: &mut [f64]) {
        let phi = self.phi.row(s * self.m + a);
        let (h, d, k) = (self.hidden, phi.len(), self.k);
        let z = self.hidden_layer(&phi);
        let o = h * d + h;
        let w2 = nalgebra::DMatrixView::from_slice(&self.theta[o..o + k * h], k, h);
        let y = w2 * z;
        for (out, (yi, bi)) in out.iter_mut().zip(y.iter().zip(&self.theta[o + k * h..])) {
            *out = yi + bi;
        }
    }
    fn backward(&mut self, s: usize, a: usize, grad_out: &[f64], lr: f64) {
        let phi = self.phi.row(s * self.m + a);
        let (h, d, k) = (self.hidden, phi.len(), self.k);
        let z = self.hidden_layer(&phi);
        let o = h * d + h;
        let g = DVector::from_column_slice(grad_out);
        // Backpropagate through W₂ before changing it.
        let w2 = nalgebra::DMatrixView::from_slice(&self.theta[o..o + k * h], k, h);
        let dz = (w2.transpose() * &g).component_mul(&z.map(|x| 1.0 - x * x));
        DMatrixViewMut::from_slice(&mut self.theta[o..o + k * h], k, h).ger(-lr, &g, &z, 1.0);
        for (b, gi) in self.theta[o + k * h..].iter_mut().zip(grad_out) {
            *b -= lr * gi;
        }
        DMatrixViewMut::from_slice(&mut self.theta[..h * d], h, d).ger(-lr, &dz, &phi, 1.0);
        for (b, gi) in self.theta[h * d..h * d + h].iter_mut().zip(dz.iter()) {
            *b -= lr * gi;
        }
    }
    fn params(&self) -> &[f64] {
        &self.theta
    }
    fn params_mut(&mut self) -> &mut [f64] {
        &mut self.theta
    }
    fn boxed_clone(&self) -> Box<dyn Approximator> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A finite-difference check of `backward` for the MLP: one SGD step with a tiny
    /// learning rate changes `½‖out‖²` by `−lr‖∇‖²`.
    #[test]
    fn mlp_and_linear_gradients_are_correct() {
        for kind in [
            Approximation::Linear { features: 5 },
            Approximation::Mlp {
                features: 5,
                hidden: 7,
            },
        ] {
            let mut f = build(kind, 3, 2, &[0.3, -0.2], 1);
            let mut out = [0.0; 2];
            f.forward(2, 1, &mut out);
            let loss = |o: &[f64; 2]| 0.5 * (o[0] * o[0] + o[1] * o[1]);
            let before = loss(&out);
            let theta0 = f.params().to_vec();
            let lr = 1e-6;
            f.backward(2, 1, &out, lr);
            let step: f64 = f
                .params()
                .iter()
                .zip(&theta0)
                .map(|(a, b)| (a - b).powi(2))
                .sum();
            let grad_norm2 = step / (lr * lr);
            let mut after = [0.0; 2];
            f.forward(2, 1, &mut after);
            let predicted = -lr * grad_norm2;
            assert!(
                ((loss(&after) - before) - predicted).abs() < 1e-3 * predicted.abs(),
                "{kind:?}"
            );
        }
    }
}
