//! Dense linear solves: faer's partial-pivoting LU (the default) and nalgebra's LU
//! (an independent implementation used to cross-check faer).

use faer::Mat;
use faer::linalg::solvers::Solve;

/// Which dense LU implementation solves the linear systems.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solver {
    Faer,
    Nalgebra,
}

/// Solves `A x = b` for a row-major `n×n` matrix `a`.
///
/// # Panics
/// If the shapes disagree, or (nalgebra only) if `A` is singular. The systems built in
/// this crate are `I − γ P^π` and `I − M` with `‖M‖∞ ≤ γ < 1`, so they are never singular.
pub fn solve(solver: Solver, a: &[f64], b: &[f64]) -> Vec<f64> {
    let n = b.len();
    assert_eq!(a.len(), n * n, "matrix must be {n}×{n}");
    match solver {
        Solver::Faer => {
            let lu = Mat::from_fn(n, n, |i, j| a[i * n + j]).partial_piv_lu();
            let mut x = Mat::from_fn(n, 1, |i, _| b[i]);
            lu.solve_in_place(&mut x);
            (0..n).map(|i| x[(i, 0)]).collect()
        }
        Solver::Nalgebra => {
            let m = nalgebra::DMatrix::from_row_slice(n, n, a);
            let rhs = nalgebra::DVector::from_column_slice(b);
            m.lu()
                .solve(&rhs)
                .expect("I − γP is non-singular for γ < 1")
                .iter()
                .copied()
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_solvers_agree_on_a_small_system() {
        let a = [4.0, 1.0, 0.5, 1.0, 3.0, -1.0, 0.0, 2.0, 5.0];
        let b = [1.0, -2.0, 3.0];
        let x = solve(Solver::Faer, &a, &b);
        let y = solve(Solver::Nalgebra, &a, &b);
        for i in 0..3 {
            let residual: f64 = (0..3).map(|j| a[i * 3 + j] * x[j]).sum::<f64>() - b[i];
            assert!(residual.abs() < 1e-12);
            assert!((x[i] - y[i]).abs() < 1e-12);
        }
    }
}
