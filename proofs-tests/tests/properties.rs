//! Property tests: random MDPs with 1–60 states, 1–6 actions, γ up to 0.999, with and
//! without terminal states and with tight, loose and zero-excluding asymmetric ranges;
//! every exact identity holds to 1e-9 (absolute, in success-probability units).

#[test]
fn exact_checks_use_the_1e_9_tolerance() {
    for check in successrl_tabular::checks::all() {
        let approximate = [
            "monte_carlo_within_ci",
            "theorem_4_5_numerical_optimiser",
            "theorem_4_5_temperature",
        ];
        if !approximate.contains(&check.name) {
            assert_eq!(check.tolerance, 1e-9, "{}", check.name);
        }
    }
}

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use successrl_tabular::checks::{self, Case};
use successrl_tabular::random::{RandomSpec, RangeKind, random_case};

fn case_strategy() -> impl Strategy<Value = Case> {
    (
        1usize..=60,
        1usize..=6,
        0.0f64..=0.999,
        any::<bool>(),
        0u8..3,
        any::<u64>(),
    )
        .prop_map(|(states, actions, gamma, terminals, kind, seed)| {
            let range = match kind {
                0 => RangeKind::Tight,
                1 => RangeKind::Loose,
                _ if terminals => RangeKind::Loose,
                _ => RangeKind::ExcludesZero,
            };
            let spec = RandomSpec {
                states,
                actions,
                gamma,
                terminals,
                range,
            };
            let (mdp, policy) = random_case(spec, &mut ChaCha8Rng::seed_from_u64(seed));
            Case { mdp, policy, seed }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn every_exact_identity_holds(case in case_strategy()) {
        for check in checks::all() {
            if check.name == checks::monte_carlo::CHECK.name {
                continue; // statistical, tested with its own false-failure rate
            }
            let m = (check.measure)(&case);
            prop_assert!(m.violation.is_none(), "{}: {:?}", check.name, m.violation);
            // Exact identities have tolerance 1e-9; the two checks that run a numerical
            // optimiser (Theorem 4.5) are held to its accuracy, 1e-6.
            prop_assert!(m.error <= check.tolerance, "{}: error {:e} at {}", check.name, m.error, m.at);
        }
    }
}
