//! The statistics of Appendix A.1: per-task normalisation by the best run, and the
//! task-stratified bootstrap behind every interval in Tables 4–6 and Figures 2–4.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A point estimate with its 95% percentile interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
}

/// Normalises one task's returns so that its best run scores 100 (Appendix A.1). The
/// paper divides by the best return, which keeps the sign of negative returns; that
/// needs a positive best. Where every return is ≤ 0 (e.g. Pendulum's costs) the returns
/// are first shifted by `floor`, the lowest return the reward bounds allow
/// (`−R₋ × episode length`), i.e. measured in the shifted-reward MDP `r + R₋ ≥ 0`.
pub fn normalise(returns: &[f64], floor: f64) -> Vec<f64> {
    let best = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let shift = if best > 0.0 { 0.0 } else { -floor };
    let denominator = best + shift;
    returns
        .iter()
        .map(|r| 100.0 * (r + shift) / denominator)
        .collect()
}

/// D4RL's normalised score `100 (R − ref_min)/(ref_max − ref_min)` (Fu et al. 2020), the
/// number other papers report for these tasks.
pub fn d4rl_score(ret: f64, [min, max]: [f64; 2]) -> f64 {
    100.0 * (ret - min) / (max - min)
}

/// The task-stratified bootstrap of Appendix A.1 over `tasks` = (task, per-seed scores):
/// each of `resamples` draws resamples the seeds of every task with replacement,
/// averages them per task, and averages the tasks with equal weight; the interval is
/// the 2.5 and 97.5 percentiles of those draws, the point estimate the equal-weight
/// mean of the task means. Tasks are taken in name order, so the result does not depend
/// on the order they are given in; `seed` fixes the draws.
pub fn stratified_bootstrap(tasks: &[(&str, &[f64])], resamples: usize, seed: u64) -> Interval {
    let mut tasks: Vec<(&str, &[f64])> = tasks.to_vec();
    tasks.sort_by(|a, b| a.0.cmp(b.0));
    assert!(
        tasks.iter().all(|(_, s)| !s.is_empty()) && !tasks.is_empty(),
        "every task needs at least one score"
    );
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len() as f64;
    let point = tasks.iter().map(|(_, s)| mean(s)).sum::<f64>() / tasks.len() as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: Vec<f64> = (0..resamples)
        .map(|_| {
            let total: f64 = tasks
                .iter()
                .map(|(_, s)| {
                    let picked: f64 = (0..s.len()).map(|_| s[rng.random_range(0..s.len())]).sum();
                    picked / s.len() as f64
                })
                .sum();
            total / tasks.len() as f64
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    Interval {
        mean: point,
        lo: percentile(&draws, 2.5),
        hi: percentile(&draws, 97.5),
    }
}

/// The `q`-th percentile of sorted `xs`, interpolating linearly between order statistics
/// (numpy's default).
pub fn percentile(xs: &[f64], q: f64) -> f64 {
    let pos = q / 100.0 * (xs.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos.fract());
    match xs.get(i + 1) {
        Some(next) => xs[i] + frac * (next - xs[i]),
        None => xs[i],
    }
}

/// The mean of `xs` with its 95% Student-t interval, `mean ± t₀.₉₇₅,ₙ₋₁ · s/√n` (sample
/// standard deviation); a single value has no interval (`lo = hi = mean`). For a few
/// seeds of one task, where a bootstrap over 3 values has only 10 distinct resamples.
pub fn t_interval(xs: &[f64]) -> Interval {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return Interval {
            mean,
            lo: mean,
            hi: mean,
        };
    }
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let t = StudentsT::new(0.0, 1.0, n - 1.0)
        .expect("n ≥ 2 degrees of freedom")
        .inverse_cdf(0.975);
    let half = t * sd / n.sqrt();
    Interval {
        mean,
        lo: mean - half,
        hi: mean + half,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use statrs::distribution::{ContinuousCDF, StudentsT};

    /// N(μ, σ²) by Box–Muller.
    fn normal(rng: &mut ChaCha8Rng, mu: f64, sigma: f64) -> f64 {
        let (u, v): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random());
        mu + sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    #[test]
    fn normalisation_puts_the_best_run_at_100_and_keeps_signs() {
        assert_eq!(normalise(&[50.0, 200.0, -20.0], -1e9), [25.0, 100.0, -10.0]);
        // All costs: shifted by the floor so the best is 100 and the floor 0.
        let n = normalise(&[-150.0, -1200.0], -3000.0);
        assert!((n[0] - 100.0).abs() < 1e-12);
        assert!((n[1] - 100.0 * 1800.0 / 2850.0).abs() < 1e-12);
    }

    /// One task of normal data: the percentile bootstrap of the mean agrees with the
    /// t-interval.
    #[test]
    fn one_normal_task_matches_the_t_interval() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f64> = (0..400).map(|_| normal(&mut rng, 5.0, 2.0)).collect();
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let t = StudentsT::new(0.0, 1.0, n - 1.0)
            .unwrap()
            .inverse_cdf(0.975);
        let (lo, hi) = (mean - t * sd / n.sqrt(), mean + t * sd / n.sqrt());
        let b = stratified_bootstrap(&[("a", &xs)], 20_000, 7);
        assert!((b.mean - mean).abs() < 1e-12);
        let width = hi - lo;
        assert!((b.lo - lo).abs() < 0.05 * width, "{b:?} vs [{lo}, {hi}]");
        assert!((b.hi - hi).abs() < 0.05 * width, "{b:?} vs [{lo}, {hi}]");
    }

    /// Three values: t₀.₉₇₅,₂ = 4.302653 (tables), s = 2 for {1, 3, 5}.
    #[test]
    fn t_interval_of_three_seeds() {
        let i = t_interval(&[1.0, 3.0, 5.0]);
        let half = 4.302653 * 2.0 / 3f64.sqrt();
        assert!((i.mean - 3.0).abs() < 1e-12);
        assert!((i.lo - (3.0 - half)).abs() < 1e-5 && (i.hi - (3.0 + half)).abs() < 1e-5);
        assert_eq!(
            t_interval(&[2.5]),
            Interval {
                mean: 2.5,
                lo: 2.5,
                hi: 2.5
            }
        );
    }

    #[test]
    fn task_order_does_not_matter() {
        let (a, b, c) = ([1.0, 5.0, 3.0], [10.0, 12.0], [-4.0, 0.0, 7.0, 2.0]);
        let one = stratified_bootstrap(&[("x", &a), ("y", &b), ("z", &c)], 5000, 3);
        let two = stratified_bootstrap(&[("z", &c), ("x", &a), ("y", &b)], 5000, 3);
        assert_eq!(one, two);
    }

    #[test]
    fn a_single_seed_per_task_has_no_spread() {
        let i = stratified_bootstrap(&[("x", &[40.0]), ("y", &[80.0])], 1000, 0);
        assert_eq!((i.mean, i.lo, i.hi), (60.0, 60.0, 60.0));
    }

    /// Against the exact bootstrap distribution, enumerated: two tasks of three seeds
    /// give 27 × 27 equally likely resamples.
    #[test]
    fn percentiles_match_the_enumerated_bootstrap_distribution() {
        let (a, b) = ([0.0, 30.0, 100.0], [50.0, 55.0, 90.0]);
        let resample_means = |s: &[f64; 3]| -> Vec<f64> {
            let mut out = Vec::new();
            for i in s {
                for j in s {
                    for k in s {
                        out.push((i + j + k) / 3.0);
                    }
                }
            }
            out
        };
        let mut exact: Vec<f64> = Vec::new();
        for x in resample_means(&a) {
            for y in resample_means(&b) {
                exact.push((x + y) / 2.0);
            }
        }
        let n = exact.len() as f64;
        let below = |v: f64| exact.iter().filter(|&&e| e < v).count() as f64 / n;
        let at_most = |v: f64| exact.iter().filter(|&&e| e <= v).count() as f64 / n;
        let i = stratified_bootstrap(&[("a", &a), ("b", &b)], 200_000, 11);
        assert!((i.mean - exact.iter().sum::<f64>() / n).abs() < 1e-9);
        for (v, q) in [(i.lo, 0.025), (i.hi, 0.975)] {
            assert!(
                below(v) <= q + 0.005 && at_most(v) >= q - 0.005,
                "{v} at {q}"
            );
        }
    }
}
