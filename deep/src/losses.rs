//! Tensor forms of the critic losses in [`successrl_tabular::losses`], one value per row
//! (`[B]`), differentiable through burn's autodiff. Each is tested against its scalar
//! definition, value and gradient (`tests/losses_match_scalar.rs`).

use crate::special::{digamma, ln_gamma};
use burn::tensor::Tensor;
use burn::tensor::activation::{log_softmax, relu};

/// `½(x − y)²` (TD), as [`successrl_tabular::losses::mse`].
pub fn mse(x: Tensor<1>, y: Tensor<1>) -> Tensor<1> {
    (x - y).square().mul_scalar(0.5)
}

/// `softplus(z) − y z`, the BCE of a logit against a soft target (Ps⁺), as
/// [`successrl_tabular::losses::bce_with_logit`]; `softplus(z) = max(z, 0) + ln(1 + e^{−|z|})`.
pub fn bce_with_logit(z: Tensor<1>, y: Tensor<1>) -> Tensor<1> {
    let softplus = relu(z.clone()) + z.clone().abs().neg().exp().log1p();
    softplus - y * z
}

/// `−Σ_k t_k log softmax(z)_k` per row (HL-Gauss, C51, two-hot), as
/// [`successrl_tabular::losses::cross_entropy_logits`].
pub fn cross_entropy_logits(logits: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    (log_softmax(logits, 1) * target)
        .sum_dim(1)
        .squeeze_dim::<1>(1)
        .neg()
}

/// `KL(Beta(α*, β*) ‖ Beta(α, β))` per row (Section 4.6), as
/// [`successrl_tabular::losses::beta_kl`]. The target parameters are constants (no
/// gradient flows into them).
pub fn beta_kl(
    target_alpha: Tensor<1>,
    target_beta: Tensor<1>,
    alpha: Tensor<1>,
    beta: Tensor<1>,
) -> Tensor<1> {
    let (a1, b1) = (target_alpha.detach(), target_beta.detach());
    let ln_beta =
        |a: Tensor<1>, b: Tensor<1>| ln_gamma(a.clone()) + ln_gamma(b.clone()) - ln_gamma(a + b);
    let psi_sum = digamma(a1.clone() + b1.clone());
    ln_beta(alpha.clone(), beta.clone()) - ln_beta(a1.clone(), b1.clone())
        + (a1.clone() - alpha.clone()) * digamma(a1.clone())
        + (b1.clone() - beta.clone()) * digamma(b1.clone())
        + (alpha + beta - a1 - b1) * psi_sum
}
