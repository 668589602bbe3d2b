//! The paper's claims as measurable checks on concrete MDPs.
//!
//! Each check is a function from a [`Case`] to a [`Measured`] error with a stated
//! tolerance; `successrl verify` runs them all on random MDPs and the integration tests
//! in `proofs-tests/` run each one (one file per theorem).

pub mod affine;
pub mod bayes;
pub mod bellman;
pub mod monte_carlo;
pub mod optimality;
pub mod solvers;

use crate::mdp::{Mdp, Policy};
use crate::random::{RandomSpec, random_case};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// An MDP, the policy to evaluate, and a seed for any sampling the check does.
#[derive(Clone, Debug)]
pub struct Case {
    pub mdp: Mdp,
    pub policy: Policy,
    pub seed: u64,
}

impl Case {
    /// A reproducible random number generator for this case.
    pub fn rng(&self) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.seed)
    }
}

/// The error a check measured on one case, where it was largest, and any qualitative
/// violation (a claim that failed regardless of the numeric error).
#[derive(Clone, Debug, PartialEq)]
pub struct Measured {
    pub error: f64,
    pub at: String,
    pub violation: Option<String>,
}

impl Measured {
    /// The largest of `(error, location)` pairs (`0` with no pairs).
    pub fn worst(pairs: impl IntoIterator<Item = (f64, String)>) -> Self {
        let mut out = Self {
            error: 0.0,
            at: String::new(),
            violation: None,
        };
        for (error, at) in pairs {
            if worse(error, out.error) {
                out.error = error;
                out.at = at;
            }
        }
        out
    }

    /// The larger of two measurements (the first violation is kept).
    pub fn max(self, other: Self) -> Self {
        let violation = self.violation.clone().or(other.violation.clone());
        let mut out = if worse(other.error, self.error) {
            other
        } else {
            self
        };
        out.violation = violation;
        out
    }
}

/// Whether `error` is worse than `current`; NaN is worse than anything, so a NaN error
/// can never pass a check.
fn worse(error: f64, current: f64) -> bool {
    error > current || (error.is_nan() && !current.is_nan())
}

/// Whether an error passes a tolerance (false for NaN).
fn within(error: f64, tolerance: f64) -> bool {
    error <= tolerance
}

/// A named claim with its tolerance.
pub struct Check {
    pub name: &'static str,
    pub tolerance: f64,
    /// What the error counts: `absolute` (in the quantity's own unit) or `CI
    /// half-widths` (Monte Carlo: distance to the exact value over the interval's
    /// half-width, so at most 1 inside it).
    pub unit: &'static str,
    pub measure: fn(&Case) -> Measured,
}

/// The outcome of one check over many cases.
#[derive(Clone, Debug, Serialize)]
pub struct CheckResult {
    pub name: String,
    pub max_error: f64,
    pub tolerance: f64,
    /// The unit of `max_error` and `tolerance` ([`Check::unit`]).
    pub unit: String,
    pub passed: bool,
    /// Where the error was largest, or the first violation.
    pub worst: String,
}

/// Every check, in the order `successrl verify` prints them.
pub fn all() -> Vec<Check> {
    vec![
        solvers::CHECK,
        affine::THEOREM_4_2,
        affine::THEOREM_4_4,
        bellman::RECURSION_5,
        bellman::N_STEP_TARGETS,
        monte_carlo::CHECK,
        optimality::OPTIMAL_POLICIES,
        optimality::FULL_RANGE,
        bayes::POSTERIOR,
        bayes::NUMERICAL_OPTIMISER,
        bayes::TEMPERATURE,
    ]
}

/// `count` random cases (up to 60 states, 6 actions, `γ ≤ 0.999`) from `seed`.
pub fn random_cases(count: usize, seed: u64) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|i| {
            let spec = RandomSpec::sample(&mut rng, 60, 6, 0.999);
            let (mdp, policy) = random_case(spec, &mut rng);
            Case {
                mdp,
                policy,
                seed: seed.wrapping_mul(1_000_003).wrapping_add(i as u64),
            }
        })
        .collect()
}

/// Runs one check on every case, spread over the available cores.
pub fn run(check: &Check, cases: &[Case]) -> CheckResult {
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    let chunk = cases.len().div_ceil(threads).max(1);
    let total = std::thread::scope(|scope| {
        let workers: Vec<_> = cases
            .chunks(chunk)
            .enumerate()
            .map(|(c, part)| scope.spawn(move || measure_all(check, part, c * chunk)))
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("a check panicked"))
            .fold(Measured::worst([]), Measured::max)
    });
    let passed = within(total.error, check.tolerance) && total.violation.is_none();
    CheckResult {
        name: check.name.to_string(),
        max_error: total.error,
        tolerance: check.tolerance,
        unit: check.unit.to_string(),
        passed,
        worst: total.violation.unwrap_or(total.at),
    }
}

/// The worst measurement over `cases`, labelled with case indices from `first`.
fn measure_all(check: &Check, cases: &[Case], first: usize) -> Measured {
    let mut total = Measured::worst([]);
    for (i, case) in cases.iter().enumerate() {
        let mut m = (check.measure)(case);
        let label = format!(
            "case {} ({} states, {} actions, γ={:.4})",
            first + i,
            case.mdp.states(),
            case.mdp.actions(),
            case.mdp.gamma()
        );
        m.at = format!("{label}: {}", m.at);
        if let Some(v) = &mut m.violation {
            *v = format!("{label}: {v}");
        }
        total = total.max(m);
    }
    total
}

/// `max_i |a_i − b_i|` with the index where it occurs.
pub(crate) fn max_abs_diff(a: &[f64], b: &[f64]) -> (f64, usize) {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .enumerate()
        .fold(
            (0.0, 0),
            |acc, (i, d)| if worse(d, acc.0) { (d, i) } else { acc },
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_error_is_the_worst_and_fails() {
        let m = Measured::worst([
            (1e-12, "a".into()),
            (f64::NAN, "b".into()),
            (1.0, "c".into()),
        ]);
        assert!(m.error.is_nan() && m.at == "b");
        assert!(!within(m.error, 1e-9));
    }
}
