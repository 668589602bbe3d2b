//! `ln Γ` and `ψ` (digamma) as differentiable tensor expressions, for the β-KL loss
//! (burn has no lgamma/digamma ops). Both shift the argument up by 6 with the recurrences
//! `ln Γ(x) = ln Γ(x+6) − Σ_{k<6} ln(x+k)`, `ψ(x) = ψ(x+6) − Σ_{k<6} 1/(x+k)` and use the
//! asymptotic series at `z = x + 6 ≥ 6`, whose truncation error there is below 1e-9 —
//! far under f32 resolution. Valid for `x > 0` (the clamped Beta parameters are ≥ 1e-3).

use burn::tensor::Tensor;

const SHIFT: usize = 6;

/// `ln Γ(x)` elementwise, `x > 0`.
pub fn ln_gamma<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let mut logs = x.clone().log();
    for k in 1..SHIFT {
        logs = logs + x.clone().add_scalar(k as f64).log();
    }
    let z = x.add_scalar(SHIFT as f64);
    let inv = z.clone().recip();
    let inv2 = inv.clone().square();
    // Stirling: (z − ½) ln z − z + ½ ln 2π + 1/(12z) − 1/(360z³) + 1/(1260z⁵).
    let series = inv.clone()
        * (inv2.clone() * (inv2.mul_scalar(1.0 / 1260.0).sub_scalar(1.0 / 360.0)))
            .add_scalar(1.0 / 12.0);
    let stirling = z.clone().sub_scalar(0.5) * z.clone().log() - z
        + 0.5 * (2.0 * std::f64::consts::PI).ln()
        + series;
    stirling - logs
}

/// `ψ(x) = d ln Γ(x)/dx` elementwise, `x > 0`.
pub fn digamma<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let mut recips = x.clone().recip();
    for k in 1..SHIFT {
        recips = recips + x.clone().add_scalar(k as f64).recip();
    }
    let z = x.add_scalar(SHIFT as f64);
    let inv = z.clone().recip();
    let inv2 = inv.clone().square();
    // ln z − 1/(2z) − 1/(12z²) + 1/(120z⁴) − 1/(252z⁶).
    let series = inv2.clone()
        * (inv2.clone() * (inv2.mul_scalar(-1.0 / 252.0).add_scalar(1.0 / 120.0)))
            .sub_scalar(1.0 / 12.0);
    z.log() - inv.mul_scalar(0.5) + series - recips
}
