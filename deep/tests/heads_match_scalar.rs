//! Every deep rule head (`successrl_deep::heads`), loss and special function against the
//! scalar definitions of the tabular crate, on seeded random critic outputs: readouts,
//! ensemble-aggregated targets, per-row losses and — through burn's autodiff — the loss
//! gradients with respect to the raw outputs (against the scalar rules' analytic ones).
//! Tolerance: 1e-5 relative to `max(1, |scalar|)`; value readouts relative to the value
//! range's magnitude (they are affine images of an f32 probability, and reach 1/(1−γ) ×
//! the reward bound); the β-KL loss relative to the magnitude of its cancelling terms.

use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use successrl_deep::config::Aggregation;
use successrl_deep::heads::{Ctx, Head, Segments, Target, combine};
use successrl_deep::special::{digamma, ln_gamma};
use successrl_tabular::learners::rule::{self as scalar, Rule};
use successrl_tabular::reward_range::RewardRange;
use successrl_tabular::targets::{BinSupport, CategoricalSupport};

const ROWS: usize = 256;
const TOL: f64 = 1e-5;

fn ctx() -> Ctx {
    Ctx {
        gamma: 0.99,
        range: RewardRange::new(-3.0, 1.0).unwrap(),
    }
}

fn rules() -> Vec<Rule> {
    let (lo, hi) = (-300.0, 100.0); // the value range [−R₋, R₊]/(1 − γ)
    let bins = BinSupport::new(lo, hi, 51).unwrap();
    vec![
        Rule::Td,
        Rule::PsPlus,
        Rule::PsPlusLog,
        Rule::HlGauss {
            support: bins,
            sigma: bins.sigma(0.75).unwrap(),
        },
        Rule::C51 {
            support: CategoricalSupport::new(lo, hi, 51).unwrap(),
        },
        Rule::TwoHot {
            support: CategoricalSupport::new(lo, hi, 51).unwrap(),
        },
        Rule::BetaKl { nu_floor: 4.0 },
    ]
}

fn device() -> Device {
    Device::flex()
}

/// Raw outputs `[ROWS, K]`: logits in ±4 (TD: values in ±300).
fn outputs(rule: Rule, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
    let scale = if rule == Rule::Td { 300.0 } else { 4.0 };
    (0..ROWS)
        .map(|_| {
            (0..rule.outputs())
                .map(|_| (rng.random_range(-1.0..1.0) * scale) as f32)
                .collect()
        })
        .collect()
}

fn t2(rows: &[Vec<f32>], device: &Device) -> Tensor<2> {
    let k = rows[0].len();
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [rows.len(), k]), device)
}

fn t1(values: &[f32]) -> Tensor<1> {
    Tensor::from_data(TensorData::new(values.to_vec(), [values.len()]), &device())
}

fn read<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    let v: Vec<f32> = t.into_data().try_into_vec().unwrap();
    v.into_iter().map(f64::from).collect()
}

fn widen(row: &[f32]) -> Vec<f64> {
    row.iter().map(|&x| x.into()).collect()
}

fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    let scale: Vec<f64> = want.iter().map(|w| w.abs().max(1.0)).collect();
    assert_close_scaled(what, got, want, &scale);
}

/// `|got − want| ≤ TOL × scale` row by row, `scale` the magnitude the f32 computation
/// works at (for differences of large terms, the terms' size, not the result's).
fn assert_close_scaled(what: &str, got: &[f64], want: &[f64], scale: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let worst = got
        .iter()
        .zip(want)
        .zip(scale)
        .map(|((g, w), s)| (g - w).abs() / s)
        .fold(0.0, f64::max);
    assert!(
        worst <= TOL,
        "{what}: worst scaled error {worst:e} > {TOL:e}"
    );
}

/// The largest `|V|` of the value range `[−R₋, R₊]/(1 − γ)`: the scale at which value
/// readouts (affine in an f32 probability) are computed.
fn value_scale() -> f64 {
    let c = ctx();
    c.range.lo.abs().max(c.range.hi.abs()) / (1.0 - c.gamma)
}

#[test]
fn readouts_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for rule in rules() {
        let head = Head::new(rule, ctx());
        let out = outputs(rule, &mut rng);
        let o = || t2(&out, &device());
        let rows = || out.iter().map(|r| widen(r));
        let name = rule.name();
        let want: Vec<f64> = rows().map(|r| rule.value(&r, ctx())).collect();
        let scale = vec![value_scale(); want.len()];
        assert_close_scaled(
            &format!("{name} value"),
            &read(head.value(o())),
            &want,
            &scale,
        );
        let want: Vec<f64> = rows().map(|r| rule.success(&r, ctx())).collect();
        assert_close(&format!("{name} success"), &read(head.success(o())), &want);
        let want: Vec<f64> = rows().map(|r| rule.actor_readout(&r, ctx())).collect();
        assert_close(
            &format!("{name} actor readout"),
            &read(head.actor_readout(o())),
            &want,
        );
    }
}

/// A batch of 1-step transitions: rewards in the range (some at the bounds), a quarter
/// of the rows terminal.
fn transitions(rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<bool>) {
    let range = ctx().range;
    let reward = (0..ROWS)
        .map(|b| match b % 9 {
            0 => range.lo,
            1 => range.hi,
            _ => rng.random_range(range.lo..range.hi),
        } as f32)
        .collect();
    let terminal = (0..ROWS).map(|b| b % 4 == 3).collect();
    (reward, terminal)
}

/// The scalar rule's targets for two ensemble members (mean aggregation = a mixture with
/// weights ½, ½).
fn scalar_targets(
    rule: Rule,
    members: [&Vec<Vec<f32>>; 2],
    reward: &[f32],
    terminal: &[bool],
) -> Vec<scalar::Target> {
    (0..ROWS)
        .map(|b| {
            let outs: Vec<f64> = members.iter().flat_map(|m| widen(&m[b])).collect();
            let next = rule.next(&outs, &[0.5, 0.5], ctx());
            rule.target(reward[b].into(), terminal[b], &next, ctx())
        })
        .collect()
}

/// Clipped double Q (`critic_aggregation = "min"`): per row, the scalar rule's target
/// from the member whose own next-state quantity is the smaller, and the actor's readout
/// the smaller member readout; the rules without a scalar next-state quantity refuse.
#[test]
fn min_aggregation_takes_the_lower_member() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for rule in rules() {
        let head = Head::new(rule, ctx());
        let name = rule.name();
        if matches!(rule, Rule::C51 { .. } | Rule::BetaKl { .. }) {
            let err = head.check_aggregation(Aggregation::Min).unwrap_err();
            assert!(
                err.contains("agent.critic_aggregation") && err.contains(name),
                "{err}"
            );
            continue;
        }
        head.check_aggregation(Aggregation::Min).unwrap();
        let (a, b) = (outputs(rule, &mut rng), outputs(rule, &mut rng));
        let (reward, terminal) = transitions(&mut rng);
        let next = Head::aggregate(
            vec![head.next(t2(&a, &device())), head.next(t2(&b, &device()))],
            Aggregation::Min,
        );
        let got = match head.target(&segments(&reward, &terminal), next) {
            Target::Scalar(y) => read(y),
            Target::Probs(p) => read(p),
            Target::Beta { .. } => unreachable!("{name}"),
        };
        let want: Vec<f64> = (0..ROWS)
            .flat_map(|r| {
                let member = |m: &Vec<Vec<f32>>| rule.next(&widen(&m[r]), &[1.0], ctx());
                let (na, nb) = (member(&a), member(&b));
                let lower = match (&na, &nb) {
                    (scalar::Next::Scalar(x), scalar::Next::Scalar(y)) if y < x => nb,
                    (scalar::Next::Scalar(_), scalar::Next::Scalar(_)) => na,
                    _ => unreachable!("{name}: a scalar next-state quantity"),
                };
                match rule.target(reward[r].into(), terminal[r], &lower, ctx()) {
                    scalar::Target::Scalar(y) => vec![y],
                    scalar::Target::Probs(p) => p,
                    scalar::Target::Beta { .. } => unreachable!("{name}"),
                }
            })
            .collect();
        assert_close(&format!("{name} min target"), &got, &want);

        let readout = combine(
            [&a, &b]
                .into_iter()
                .map(|m| head.actor_readout(t2(m, &device()))),
            Aggregation::Min,
        );
        let want: Vec<f64> = (0..ROWS)
            .map(|r| {
                let f = |m: &Vec<Vec<f32>>| rule.actor_readout(&widen(&m[r]), ctx());
                f(&a).min(f(&b))
            })
            .collect();
        assert_close(&format!("{name} min readout"), &read(readout), &want);
    }
}

fn segments(reward: &[f32], terminal: &[bool]) -> Segments {
    let flags: Vec<f32> = terminal.iter().map(|&d| f32::from(u8::from(d))).collect();
    Segments {
        rewards: t1(reward).unsqueeze_dim(1),
        mask: t1(&vec![1.0; reward.len()]).unsqueeze_dim(1),
        terminal: t1(&flags),
    }
}

#[test]
fn ensemble_targets_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for rule in rules() {
        let head = Head::new(rule, ctx());
        let (a, b) = (outputs(rule, &mut rng), outputs(rule, &mut rng));
        let (reward, terminal) = transitions(&mut rng);
        let next = Head::aggregate(
            vec![head.next(t2(&a, &device())), head.next(t2(&b, &device()))],
            Aggregation::Mean,
        );
        let got = head.target(&segments(&reward, &terminal), next);
        let want = scalar_targets(rule, [&a, &b], &reward, &terminal);
        let name = rule.name();
        match got {
            Target::Scalar(y) => {
                let w: Vec<f64> = want
                    .iter()
                    .map(|t| match t {
                        scalar::Target::Scalar(y) => *y,
                        _ => unreachable!(),
                    })
                    .collect();
                assert_close(&format!("{name} target"), &read(y), &w);
            }
            Target::Probs(p) => {
                let w: Vec<f64> = want
                    .iter()
                    .flat_map(|t| match t {
                        scalar::Target::Probs(p) => p.clone(),
                        _ => unreachable!(),
                    })
                    .collect();
                assert_close(&format!("{name} target"), &read(p), &w);
            }
            Target::Beta {
                alpha,
                beta,
                at_floor,
            } => {
                let part = |t: &scalar::Target| match t {
                    scalar::Target::Beta {
                        alpha,
                        beta,
                        at_floor,
                    } => (*alpha, *beta, f64::from(u8::from(*at_floor))),
                    _ => unreachable!(),
                };
                let w: Vec<(f64, f64, f64)> = want.iter().map(part).collect();
                assert_close(
                    "beta α*",
                    &read(alpha),
                    &w.iter().map(|x| x.0).collect::<Vec<_>>(),
                );
                assert_close(
                    "beta β*",
                    &read(beta),
                    &w.iter().map(|x| x.1).collect::<Vec<_>>(),
                );
                let floors = read(at_floor);
                let mismatched = floors.iter().zip(&w).filter(|(g, w)| **g != w.2).count();
                // Rows with ν* within f32 rounding of the floor may flip; none did here.
                assert_eq!(mismatched, 0, "beta at-floor flags");
            }
        }
    }
}

/// The loss of each row and its gradient with respect to the raw outputs, through burn's
/// autodiff, against `Rule::loss` (value and analytic gradient).
#[test]
fn losses_and_gradients_match() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let ad = device().autodiff();
    for rule in rules() {
        let head = Head::new(rule, ctx());
        let (a, b) = (outputs(rule, &mut rng), outputs(rule, &mut rng));
        let (reward, terminal) = transitions(&mut rng);
        let want = scalar_targets(rule, [&a, &b], &reward, &terminal);
        let target = tensor_target(&want);
        let online = outputs(rule, &mut rng);
        let x = t2(&online, &ad).require_grad();
        let loss = head.loss(x.clone(), &target);
        let grads = loss.clone().sum().backward();
        let got_grad = read(x.grad(&grads).expect("outputs get a gradient"));
        let mut want_loss = Vec::new();
        let mut want_grad = Vec::new();
        for (row, t) in online.iter().zip(&want) {
            let mut g = vec![0.0; rule.outputs()];
            want_loss.push(rule.loss(&widen(row), t, 1.0, &mut g));
            want_grad.extend(g);
        }
        let name = rule.name();
        let scale = match &target {
            Target::Beta { alpha, beta, .. } => {
                kl_term_scale(&online, &read(alpha.clone()), &read(beta.clone()))
            }
            _ => want_loss.iter().map(|l| l.abs().max(1.0)).collect(),
        };
        assert_close_scaled(
            &format!("{name} loss"),
            &read(loss.inner()),
            &want_loss,
            &scale,
        );
        assert_close(&format!("{name} gradient"), &got_grad, &want_grad);
    }
}

/// The β-KL is a sum of `ln Γ` and `ψ` terms that cancel; its f32 error scales with the
/// terms' magnitudes `Σ |ln Γ(·)| + |(α* − α) ψ(α*)| + …`, not with the (small) result.
fn kl_term_scale(online: &[Vec<f32>], ta: &[f64], tb: &[f64]) -> Vec<f64> {
    use statrs::function::gamma::{digamma, ln_gamma};
    let softplus = |x: f64| x.exp().ln_1p().max(scalar::BETA_PARAM_MIN);
    online
        .iter()
        .zip(ta.iter().zip(tb))
        .map(|(row, (&a1, &b1))| {
            let (a1, b1) = (
                a1.max(scalar::BETA_PARAM_MIN),
                b1.max(scalar::BETA_PARAM_MIN),
            );
            let (a, b) = (softplus(row[0].into()), softplus(row[1].into()));
            1.0 + [a, b, a + b, a1, b1, a1 + b1]
                .map(|x| ln_gamma(x).abs())
                .iter()
                .sum::<f64>()
                + ((a1 - a) * digamma(a1)).abs()
                + ((b1 - b) * digamma(b1)).abs()
                + ((a + b - a1 - b1) * digamma(a1 + b1)).abs()
        })
        .collect()
}

fn tensor_target(rows: &[scalar::Target]) -> Target {
    let f = |v: Vec<f64>| t1(&v.into_iter().map(|x| x as f32).collect::<Vec<_>>());
    match &rows[0] {
        scalar::Target::Scalar(_) => Target::Scalar(f(rows
            .iter()
            .map(|t| match t {
                scalar::Target::Scalar(y) => *y,
                _ => unreachable!(),
            })
            .collect())),
        scalar::Target::Probs(p) => {
            let k = p.len();
            let flat: Vec<f32> = rows
                .iter()
                .flat_map(|t| match t {
                    scalar::Target::Probs(p) => p.iter().map(|&x| x as f32).collect::<Vec<_>>(),
                    _ => unreachable!(),
                })
                .collect();
            Target::Probs(Tensor::from_data(
                TensorData::new(flat, [rows.len(), k]),
                &device(),
            ))
        }
        scalar::Target::Beta { .. } => {
            let parts: Vec<(f64, f64)> = rows
                .iter()
                .map(|t| match t {
                    scalar::Target::Beta { alpha, beta, .. } => (*alpha, *beta),
                    _ => unreachable!(),
                })
                .collect();
            Target::Beta {
                alpha: f(parts.iter().map(|p| p.0).collect()),
                beta: f(parts.iter().map(|p| p.1).collect()),
                at_floor: f(vec![0.0; rows.len()]),
            }
        }
    }
}

#[test]
fn special_functions_match_statrs() {
    use statrs::function::gamma;
    // Log-spaced over the clamped Beta parameters' range, 1e-3 … 1e4.
    let xs: Vec<f64> = (0..400)
        .map(|i| 10f64.powf(-3.0 + 7.0 * i as f64 / 399.0))
        .collect();
    let input: Vec<f32> = xs.iter().map(|&x| x as f32).collect();
    let exact = |f: fn(f64) -> f64| input.iter().map(|&x| f(x.into())).collect::<Vec<_>>();
    assert_close("ln Γ", &read(ln_gamma(t1(&input))), &exact(gamma::ln_gamma));
    assert_close("ψ", &read(digamma(t1(&input))), &exact(gamma::digamma));
}
