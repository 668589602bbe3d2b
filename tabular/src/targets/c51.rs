//! Categorical distributional target (C51, Bellemare et al. 2017): the distribution of
//! `G + γ^j(1−d) Z(s')` on fixed atoms, projected back onto the atoms.

use super::hl_gauss::{SupportError, check_support};

/// `K` atoms `z_i = lo + i·Δz`, `Δz = (hi − lo)/(K − 1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CategoricalSupport {
    pub lo: f64,
    pub hi: f64,
    pub atoms: usize,
}

impl CategoricalSupport {
    pub fn new(lo: f64, hi: f64, atoms: usize) -> Result<Self, SupportError> {
        check_support(lo, hi, atoms)?;
        Ok(Self { lo, hi, atoms })
    }
    pub fn delta(&self) -> f64 {
        (self.hi - self.lo) / (self.atoms - 1) as f64
    }
    /// Atom `z_i`, also the value it reads out.
    pub fn atom(&self, i: usize) -> f64 {
        self.lo + i as f64 * self.delta()
    }
    /// All atoms.
    pub fn atoms(&self) -> Vec<f64> {
        (0..self.atoms).map(|i| self.atom(i)).collect()
    }
}

/// Projection of `Tz_j = clip(G + γ^j(1−d) z_j, lo, hi)` with next-state probabilities
/// `p_j`: `m_i = Σ_j clip(1 − |Tz_j − z_i|/Δz, 0, 1) p_j`, where `G = Σ_{k<j} γ^k r_k`
/// and `j = rewards.len()` (one reward for the usual one-step target).
///
/// Each `Tz_j` splits its mass between the two neighbouring atoms, which is the
/// branch-free formula evaluated in `O(K)`.
pub fn c51_project(
    rewards: &[f64],
    terminal: bool,
    next_probs: &[f64],
    gamma: f64,
    support: CategoricalSupport,
) -> Vec<f64> {
    let mut discount = 1.0;
    let mut shift = 0.0;
    for &r in rewards {
        shift += discount * r;
        discount *= gamma;
    }
    if terminal {
        discount = 0.0;
    }
    let mut m = vec![0.0; support.atoms];
    for (i, &p) in next_probs.iter().enumerate().take(support.atoms) {
        split_onto_atoms(shift + discount * support.atom(i), p, support, &mut m);
    }
    m
}

/// Two-hot encoding of a scalar target (Farebrother et al. 2024): `y` clamped to the
/// support and split between its two neighbouring atoms so that `Σ m_i z_i = y`
/// exactly. It is the C51 projection of a point mass: binning without loss of precision.
pub fn two_hot(y: f64, support: CategoricalSupport) -> Vec<f64> {
    let mut m = vec![0.0; support.atoms];
    split_onto_atoms(y, 1.0, support, &mut m);
    m
}

/// Adds mass `p` at `clip(x)` to `m`, split linearly between the two nearest atoms,
/// `m_i += p · clip(1 − |x − z_i|/Δz, 0, 1)`.
fn split_onto_atoms(x: f64, p: f64, support: CategoricalSupport, m: &mut [f64]) {
    let k = support.atoms;
    let x = x.clamp(support.lo, support.hi);
    let b = ((x - support.lo) / support.delta()).clamp(0.0, (k - 1) as f64);
    let lower = (b.floor() as usize).min(k - 1);
    let frac = b - lower as f64;
    m[lower] += p * (1.0 - frac);
    if frac > 0.0 {
        m[lower + 1] += p * frac;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::targets::readout::categorical_mean;

    /// The branch-free definition, `O(K²)`, as the reference.
    fn reference(shift: f64, discount: f64, p: &[f64], s: CategoricalSupport) -> Vec<f64> {
        let z = s.atoms();
        (0..s.atoms)
            .map(|i| {
                (0..s.atoms)
                    .map(|j| {
                        let tz = (shift + discount * z[j]).clamp(s.lo, s.hi);
                        (1.0 - (tz - z[i]).abs() / s.delta()).clamp(0.0, 1.0) * p[j]
                    })
                    .sum()
            })
            .collect()
    }

    #[test]
    fn matches_the_branch_free_definition() {
        let s = CategoricalSupport::new(-5.0, 5.0, 11).unwrap();
        let p: Vec<f64> = (0..11).map(|i| (i as f64 + 1.0) / 66.0).collect();
        for (r, d) in [(0.3, false), (-7.0, false), (2.0, true), (1.0, false)] {
            let got = c51_project(&[r], d, &p, 0.9, s);
            let want = reference(r, if d { 0.0 } else { 0.9 }, &p, s);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-12, "{got:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn two_hot_represents_the_target_exactly() {
        let s = CategoricalSupport::new(-1.0, 1.0, 5).unwrap();
        for y in [-1.0, -0.3, 0.0, 0.49, 1.0] {
            let m = two_hot(y, s);
            assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-15);
            assert!((categorical_mean(&m, &s.atoms()) - y).abs() < 1e-15);
            assert!(m.iter().filter(|&&x| x > 0.0).count() <= 2);
        }
        assert_eq!(two_hot(3.0, s), two_hot(1.0, s));
    }

    #[test]
    fn preserves_mass_and_mean_when_nothing_is_clipped() {
        let s = CategoricalSupport::new(-10.0, 10.0, 51).unwrap();
        let mut p = vec![0.0; 51];
        p[20] = 0.25;
        p[25] = 0.5;
        p[31] = 0.25;
        let m = c51_project(&[0.37, 0.2], false, &p, 0.8, s);
        assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let z = s.atoms();
        let expected = 0.37 + 0.8 * 0.2 + 0.64 * categorical_mean(&p, &z);
        assert!((categorical_mean(&m, &z) - expected).abs() < 1e-12);
    }
}
