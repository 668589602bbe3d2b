//! Each tensor target rule of `successrl_deep::targets` against its scalar home in
//! `successrl_tabular::targets`, row by row, on seeded random batches of 512 rows.
//!
//! Inputs are drawn as f32 (what the tensors hold) and the scalar rule gets the same values
//! widened to f64, so a difference measures only the f32 tensor arithmetic.
//! Tolerance: 1e-5 absolute; for the Beta concentrations `ν*, α*, β*`, which reach
//! ~1/(1−γ), 1e-5 relative to `max(1, |scalar|)`.
//! Batches include terminal rows (whose next-state inputs are NaN: they must be ignored),
//! rewards exactly at the bounds, targets outside the value support (HL-Gauss, two-hot),
//! and `n`-step segments cut by terminals (whose padding rewards are NaN).

use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use successrl_deep::targets as tensor;
use successrl_tabular::reward_range::RewardRange;
use successrl_tabular::targets::{self as scalar, BetaMoments, BinSupport, CategoricalSupport};

const TOL: f64 = 1e-5;
const ROWS: usize = 512;
const N: usize = 5;
const GAMMAS: [f64; 3] = [0.0, 0.9, 0.99];

fn ranges() -> [RewardRange; 3] {
    [
        RewardRange::new(-1.0, 3.0).unwrap(),
        RewardRange::new(0.0, 1.0).unwrap(), // R₋ = 0: a terminal state's success is 0
        RewardRange::symmetric(2.0).unwrap(),
    ]
}

/// One batch of transitions: rewards in `range` (every 8th row at `lo`, the next at `hi`),
/// at least a quarter of the rows terminal.
struct Batch {
    reward: Vec<f32>,
    terminal: Vec<bool>,
}

impl Batch {
    fn new(rng: &mut ChaCha8Rng, range: RewardRange) -> Self {
        let reward = (0..ROWS)
            .map(|b| match b % 8 {
                0 => range.lo,
                1 => range.hi,
                _ => rng.random_range(range.lo..=range.hi),
            } as f32)
            .collect();
        let terminal = (0..ROWS)
            .map(|b| b % 4 == 2 || rng.random_bool(0.2))
            .collect();
        Self { reward, terminal }
    }
    fn reward(&self) -> Tensor<1> {
        t1(&self.reward)
    }
    fn terminal(&self) -> Tensor<1> {
        flags(&self.terminal)
    }
    fn masked(&self, values: &[f32]) -> Vec<f32> {
        nan_where(values, &self.terminal)
    }
}

/// `n`-step segments: `j_b ∈ 0..=N` rewards, then NaN padding; a row with `j_b < N` is cut
/// by a terminal with probability 3/4 (else by the end of the data); a full one is
/// terminal with probability 1/4.
struct Segments {
    rewards: Vec<[f32; N]>,
    len: Vec<usize>,
    terminal: Vec<bool>,
}

impl Segments {
    fn new(rng: &mut ChaCha8Rng, range: RewardRange) -> Self {
        let len: Vec<usize> = (0..ROWS).map(|_| rng.random_range(0..=N)).collect();
        let terminal = len
            .iter()
            .map(|&j| rng.random_bool(if j < N { 0.75 } else { 0.25 }))
            .collect();
        let rewards = len
            .iter()
            .enumerate()
            .map(|(b, &j)| {
                std::array::from_fn(|k| match (k < j, (b + k) % 7) {
                    (false, _) => f32::NAN,
                    (true, 0) => range.lo as f32,
                    (true, 1) => range.hi as f32,
                    _ => rng.random_range(range.lo..=range.hi) as f32,
                })
            })
            .collect();
        Self {
            rewards,
            len,
            terminal,
        }
    }
    fn rewards(&self) -> Tensor<2> {
        t2(self.rewards.iter().map(|r| r.to_vec()), N)
    }
    fn mask(&self) -> Tensor<2> {
        let rows = self
            .len
            .iter()
            .map(|&j| (0..N).map(|k| f32::from(u8::from(k < j))).collect());
        t2(rows, N)
    }
    fn terminal(&self) -> Tensor<1> {
        flags(&self.terminal)
    }
    /// Row `b`'s rewards, as the scalar rules take them.
    fn segment(&self, b: usize) -> Vec<f64> {
        self.rewards[b][..self.len[b]]
            .iter()
            .map(|&r| f64::from(r))
            .collect()
    }
    fn masked(&self, values: &[f32]) -> Vec<f32> {
        nan_where(values, &self.terminal)
    }
}

/// 0/1 float flags.
fn flags(terminal: &[bool]) -> Tensor<1> {
    t1(&terminal
        .iter()
        .map(|&d| f32::from(u8::from(d)))
        .collect::<Vec<_>>())
}

/// `values`, NaN on terminal rows (where the rules must ignore them).
fn nan_where(values: &[f32], terminal: &[bool]) -> Vec<f32> {
    let pick = |(&v, &d): (&f32, &bool)| if d { f32::NAN } else { v };
    values.iter().zip(terminal).map(pick).collect()
}

fn device() -> Device {
    Device::flex()
}

fn t1(values: &[f32]) -> Tensor<1> {
    Tensor::from_data(TensorData::new(values.to_vec(), [values.len()]), &device())
}

fn t2(rows: impl Iterator<Item = Vec<f32>>, width: usize) -> Tensor<2> {
    let flat: Vec<f32> = rows.flatten().collect();
    let n = flat.len() / width;
    Tensor::from_data(TensorData::new(flat, [n, width]), &device())
}

fn read<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    let values: Vec<f32> = t.into_data().try_into_vec().unwrap();
    values.into_iter().map(f64::from).collect()
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> Vec<f32> {
    (0..ROWS).map(|_| rng.random_range(lo..hi) as f32).collect()
}

/// `|got − want| ≤ tol · scale(want)` elementwise, reporting the worst row.
fn assert_close(what: &str, got: &[f64], want: &[f64], tol: f64, scale: fn(f64) -> f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let (mut worst, mut at) = (0.0, 0);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs() / scale(*w);
        assert!(err.is_finite(), "{what}[{i}]: tensor {g}, scalar {w}");
        if err > worst {
            (worst, at) = (err, i);
        }
    }
    println!("{what}: worst error {worst:.2e}");
    assert!(
        worst <= tol,
        "{what}[{at}]: tensor {}, scalar {}, error {worst:e} > {tol:e}",
        got[at],
        want[at]
    );
}

fn absolute(_: f64) -> f64 {
    1.0
}

fn relative(w: f64) -> f64 {
    w.abs().max(1.0)
}

#[test]
fn td_targets_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for range in ranges() {
        for gamma in GAMMAS {
            let batch = Batch::new(&mut rng, range);
            let next = uniform(&mut rng, -20.0, 20.0);
            let got = read(tensor::td_target(
                batch.reward(),
                batch.terminal(),
                t1(&batch.masked(&next)),
                gamma,
            ));
            let want: Vec<f64> = (0..ROWS)
                .map(|b| {
                    let next = f64::from(batch.masked(&next)[b]);
                    scalar::td_target(batch.reward[b].into(), batch.terminal[b], next, gamma)
                })
                .collect();
            assert_close("td_target", &got, &want, TOL, absolute);

            let seg = Segments::new(&mut rng, range);
            let next = seg.masked(&next);
            let got = read(tensor::td_n_step(
                seg.rewards(),
                seg.mask(),
                seg.terminal(),
                t1(&next),
                gamma,
            ));
            let want: Vec<f64> = (0..ROWS)
                .map(|b| scalar::td_n_step(&seg.segment(b), seg.terminal[b], next[b].into(), gamma))
                .collect();
            assert_close("td_n_step", &got, &want, TOL, absolute);
        }
    }
}

#[test]
fn psplus_targets_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for range in ranges() {
        for gamma in GAMMAS {
            let batch = Batch::new(&mut rng, range);
            let next = batch.masked(&uniform(&mut rng, 0.0, 1.0));
            let got = read(tensor::psplus_target(
                batch.reward(),
                batch.terminal(),
                t1(&next),
                gamma,
                range,
            ));
            let want: Vec<f64> = (0..ROWS)
                .map(|b| {
                    let (r, d) = (batch.reward[b].into(), batch.terminal[b]);
                    scalar::psplus_target(r, d, next[b].into(), gamma, range)
                })
                .collect();
            assert_close("psplus_target", &got, &want, TOL, absolute);

            let seg = Segments::new(&mut rng, range);
            let next = seg.masked(&uniform(&mut rng, 0.0, 1.0));
            let got = read(tensor::psplus_n_step(
                seg.rewards(),
                seg.mask(),
                seg.terminal(),
                t1(&next),
                gamma,
                range,
            ));
            let want: Vec<f64> = (0..ROWS)
                .map(|b| {
                    let (r, d) = (seg.segment(b), seg.terminal[b]);
                    scalar::psplus_n_step(&r, d, next[b].into(), gamma, range)
                })
                .collect();
            assert_close("psplus_n_step", &got, &want, TOL, absolute);
        }
    }
}

#[test]
fn hl_gauss_projections_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let supports = [
        BinSupport::new(-10.0, 10.0, 51).unwrap(),
        BinSupport::new(-3.0, 17.0, 21).unwrap(),
        BinSupport::new(0.0, 1.0, 4).unwrap(),
    ];
    for support in supports {
        for ratio in [0.25, 0.75, 2.0] {
            let sigma = support.sigma(ratio).unwrap();
            let span = support.hi - support.lo;
            // A fifth of the rows outside the support (clamped), some exactly at its ends.
            let y: Vec<f32> = (0..ROWS)
                .map(|b| match b % 10 {
                    0 => support.lo - rng.random_range(0.0..span),
                    1 => support.hi + rng.random_range(0.0..1e3),
                    2 => support.lo,
                    3 => support.hi,
                    _ => rng.random_range(support.lo..support.hi),
                } as f32)
                .collect();
            let got = read(tensor::hl_gauss_project(t1(&y), support, sigma));
            let want: Vec<f64> = y
                .iter()
                .flat_map(|&y| scalar::hl_gauss_project(y.into(), support, sigma))
                .collect();
            assert_close("hl_gauss_project", &got, &want, TOL, absolute);
        }
    }
}

#[test]
fn c51_projections_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let supports = [
        CategoricalSupport::new(-10.0, 10.0, 51).unwrap(),
        CategoricalSupport::new(-1.0, 4.0, 11).unwrap(),
    ];
    for support in supports {
        // Rewards reach past the support so that some Tz_j are clipped.
        let range = RewardRange::new(1.5 * support.lo, 1.5 * support.hi).unwrap();
        for gamma in GAMMAS {
            let batch = Batch::new(&mut rng, range);
            let k = support.atoms;
            // Random distributions; every 5th row a point mass on one atom.
            let probs: Vec<Vec<f32>> = (0..ROWS)
                .map(|b| {
                    let mut p: Vec<f64> = if b % 5 == 0 {
                        let at = rng.random_range(0..k);
                        (0..k).map(|i| f64::from(u8::from(i == at))).collect()
                    } else {
                        (0..k).map(|_| rng.random::<f64>().powi(3)).collect()
                    };
                    let total: f64 = p.iter().sum();
                    p.iter_mut().for_each(|x| *x /= total);
                    p.into_iter().map(|x| x as f32).collect()
                })
                .collect();
            let got = read(tensor::c51_project(
                batch.reward(),
                batch.terminal(),
                t2(probs.iter().cloned(), k),
                gamma,
                support,
            ));
            let want: Vec<f64> = (0..ROWS)
                .flat_map(|b| {
                    let p: Vec<f64> = probs[b].iter().map(|&x| x.into()).collect();
                    let r = [f64::from(batch.reward[b])];
                    scalar::c51_project(&r, batch.terminal[b], &p, gamma, support)
                })
                .collect();
            assert_close("c51_project", &got, &want, TOL, absolute);

            let seg = Segments::new(&mut rng, range);
            let got = read(tensor::c51_n_step(
                seg.rewards(),
                seg.mask(),
                seg.terminal(),
                t2(probs.iter().cloned(), k),
                gamma,
                support,
            ));
            let want: Vec<f64> = (0..ROWS)
                .flat_map(|b| {
                    let p: Vec<f64> = probs[b].iter().map(|&x| x.into()).collect();
                    scalar::c51_project(&seg.segment(b), seg.terminal[b], &p, gamma, support)
                })
                .collect();
            assert_close("c51_n_step", &got, &want, TOL, absolute);
        }
    }
}

#[test]
fn two_hot_encodings_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let supports = [
        CategoricalSupport::new(-10.0, 10.0, 51).unwrap(),
        CategoricalSupport::new(-3.0, 17.0, 21).unwrap(),
        CategoricalSupport::new(0.0, 1.0, 2).unwrap(),
        // MT80's 204 atoms on Pendulum's value range [−16.27, 0]/(1 − 0.99): positions
        // up to 203 atoms, where f32 rounding is largest.
        CategoricalSupport::new(-1627.3, 0.0, 204).unwrap(),
    ];
    for support in supports {
        let (span, k) = (support.hi - support.lo, support.atoms);
        // A fifth of the rows outside the support (clipped to the end atoms), some exactly
        // at its ends, some exactly on an interior atom.
        let y: Vec<f32> = (0..ROWS)
            .map(|b| match b % 10 {
                0 => support.lo - rng.random_range(0.0..span),
                1 => support.hi + rng.random_range(0.0..1e3),
                2 => support.lo,
                3 => support.hi,
                4 => support.atom(rng.random_range(0..k)),
                _ => rng.random_range(support.lo..support.hi),
            } as f32)
            .collect();
        let got = read(tensor::two_hot(t1(&y), support));
        let want: Vec<f64> = y
            .iter()
            .flat_map(|&y| scalar::two_hot(y.into(), support))
            .collect();
        assert_close("two_hot", &got, &want, TOL, absolute);
        // Rows outside the support put all their mass on the nearer end atom.
        for (b, row) in got.chunks(k).enumerate() {
            let end = match b % 10 {
                0 => Some(0),
                1 => Some(k - 1),
                _ => None,
            };
            if let Some(end) = end {
                let one_hot: Vec<f64> = (0..k).map(|i| f64::from(u8::from(i == end))).collect();
                assert_eq!(row, one_hot.as_slice(), "row {b}: y = {}", y[b]);
            }
        }
    }
}

#[test]
fn beta_targets_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut certain = 0;
    for range in ranges() {
        for gamma in GAMMAS {
            for nu_floor in [0.0, 4.0] {
                let batch = Batch::new(&mut rng, range);
                // Next-state Betas from flat (α, β ≈ 0.05) to sharp (α + β ≈ 1000).
                let next: Vec<BetaMoments> = (0..ROWS)
                    .map(|_| {
                        let alpha = 10f64.powf(rng.random_range(-1.3..2.7));
                        let beta = 10f64.powf(rng.random_range(-1.3..2.7));
                        BetaMoments::of(alpha, beta)
                    })
                    .collect();
                let mean = batch.masked(&next.iter().map(|m| m.mean as f32).collect::<Vec<_>>());
                let var = batch.masked(&next.iter().map(|m| m.var as f32).collect::<Vec<_>>());
                let got = tensor::beta_target(
                    batch.reward(),
                    batch.terminal(),
                    t1(&mean),
                    t1(&var),
                    gamma,
                    range,
                    nu_floor,
                );
                let want: Vec<scalar::BetaTarget> = (0..ROWS)
                    .map(|b| {
                        let next = BetaMoments {
                            mean: mean[b].into(),
                            var: var[b].into(),
                        };
                        let (r, d) = (batch.reward[b].into(), batch.terminal[b]);
                        scalar::beta_target(r, d, next, gamma, range, nu_floor)
                    })
                    .collect();
                certain += want.iter().filter(|t| t.var == 0.0).count();
                let field =
                    |f: fn(&scalar::BetaTarget) -> f64| want.iter().map(f).collect::<Vec<_>>();
                assert_close(
                    "beta mean",
                    &read(got.mean),
                    &field(|t| t.mean),
                    TOL,
                    absolute,
                );
                assert_close("beta var", &read(got.var), &field(|t| t.var), TOL, absolute);
                assert_close("beta nu", &read(got.nu), &field(|t| t.nu), TOL, relative);
                assert_close(
                    "beta alpha",
                    &read(got.alpha),
                    &field(|t| t.alpha),
                    TOL,
                    relative,
                );
                assert_close(
                    "beta beta",
                    &read(got.beta),
                    &field(|t| t.beta),
                    TOL,
                    relative,
                );
            }
        }
    }
    // Rows with v* = 0 (terminal, r = lo = 0, R₋ = 0) exercise the 0/0 → ν_floor case.
    assert!(certain > 0);
}

/// Definition 4.3 posed per task (`agent.task_bounds = "per-task"`): the tensor `n`-step
/// Ps⁺ target on a task's rewards carried into the set's range by
/// [`RewardRange::map_into`] is the scalar target of the task in its own bounds, on its
/// raw rewards (segments of 1 to `N` steps without a terminal: a terminal state's success
/// probability is its bounds' own, which the loaders check before mapping).
#[test]
fn per_task_n_step_targets_are_definition_4_3_per_task() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let r = |lo, hi| RewardRange::new(lo, hi).unwrap();
    // (a task's own bounds, the set's): the pendulum at × 0.01 in the × 100 one's, a DMC
    // task in MT80's union, a two-sided task in a wider two-sided range.
    let pairs = [
        (r(-0.162_7, 0.0), r(-1627.0, 0.0)),
        (r(0.0, 2.0), r(0.0, 20.0)),
        (r(-1.0, 3.0), r(-5.0, 10.0)),
    ];
    for (own, shared) in pairs {
        for gamma in GAMMAS {
            let lengths: Vec<usize> = (0..ROWS).map(|_| rng.random_range(1..=N)).collect();
            let raw: Vec<Vec<f32>> = (0..ROWS)
                .map(|_| {
                    (0..N)
                        .map(|_| rng.random_range(own.lo..own.hi) as f32)
                        .collect()
                })
                .collect();
            let mapped = raw.iter().map(|row| {
                row.iter()
                    .map(|&x| own.map_into(&shared, x.into()) as f32)
                    .collect::<Vec<f32>>()
            });
            let mask = lengths.iter().map(|&j| {
                (0..N)
                    .map(|k| if k < j { 1.0 } else { 0.0 })
                    .collect::<Vec<f32>>()
            });
            let next = uniform(&mut rng, 0.0, 1.0);
            let got = read(tensor::psplus_n_step(
                t2(mapped, N),
                t2(mask, N),
                flags(&[false; ROWS]),
                t1(&next),
                gamma,
                shared,
            ));
            let want: Vec<f64> = (0..ROWS)
                .map(|b| {
                    let segment: Vec<f64> =
                        raw[b][..lengths[b]].iter().map(|&x| x.into()).collect();
                    scalar::psplus_n_step(&segment, false, next[b].into(), gamma, own)
                })
                .collect();
            assert_close("per-task psplus_n_step", &got, &want, TOL, absolute);
        }
    }
}
