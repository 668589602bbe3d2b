//! Dense linear solves: faer's partial-pivoting LU (the default) and nalgebra's LU
//! (an independent implementation used to cross-check faer).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::factor::{
    PartialPivLuParams, lu_in_place, lu_in_place_scratch,
};
use faer::linalg::lu::partial_pivoting::solve::{
    solve_transpose_in_place, solve_transpose_in_place_scratch,
};
use faer::{Auto, Mat, MatRef, Par, Spec};

/// Below this size faer's LU runs sequentially: on the 2-core machine of
/// `BENCHMARKS.md` its threaded LU was slower up to n = 1000 (2.1 vs 5.5 ms at 500,
/// 16.7 vs 21.4 ms at 1000) and faster at 2000 (85 vs 105 ms).
const PARALLEL_FROM: usize = 1500;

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
            // faer is column-major: the row-major `A` read column-major is `Aᵀ`, so
            // factor `Aᵀ = P⁻¹LU` in place (a contiguous copy, no transposing pass) and
            // solve `(Aᵀ)ᵀ x = b` with the transposed triangular solves. The low-level
            // in-place routines avoid the extra L/U copies of `Mat::partial_piv_lu`.
            let par = if n >= PARALLEL_FROM {
                faer::get_global_parallelism()
            } else {
                Par::Seq
            };
            let params = Spec::new(<PartialPivLuParams as Auto<f64>>::auto());
            let mut lu = MatRef::from_column_major_slice(a, n, n).to_owned();
            let (mut perm, mut perm_inv) = (vec![0usize; n], vec![0usize; n]);
            let scratch = lu_in_place_scratch::<usize, f64>(n, n, par, params)
                .or(solve_transpose_in_place_scratch::<usize, f64>(n, 1, par));
            let mut buffer = MemBuffer::new(scratch);
            let (_, row_perm) = lu_in_place(
                lu.as_mut(),
                &mut perm,
                &mut perm_inv,
                par,
                MemStack::new(&mut buffer),
                params,
            );
            let mut x = Mat::from_fn(n, 1, |i, _| b[i]);
            solve_transpose_in_place(
                lu.as_ref(),
                lu.as_ref(),
                row_perm,
                x.as_mut(),
                par,
                MemStack::new(&mut buffer),
            );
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
