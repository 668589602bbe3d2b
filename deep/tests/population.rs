//! Population mode (issue 8): several seeds trained in one agent, each seed's networks a
//! block of one batched network, are the agents their separate runs would train.

use burn::tensor::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use successrl_deep::agent::{Agent, UpdateStats};
use successrl_deep::config::Config;
use successrl_deep::env::{Environment, pendulum::Pendulum};
use successrl_deep::nets::MlpShape;
use successrl_deep::params::NamedTensor;
use successrl_deep::replay::{Replay, Transition};

const SEEDS: usize = 3;
/// Two tasks with different target entropies (−0.5 and −1), so a seed reading another
/// task's (or seed's) row would show.
const TASKS: [usize; 2] = [1, 2];

fn config(rule: &str) -> Config {
    let mut c = Config::preset("pendulum").unwrap();
    c.agent.rule = rule.into();
    c.agent.critics = 2;
    c.agent.actor = MlpShape {
        width: 16,
        depth: 3,
    };
    c.agent.critic = MlpShape {
        width: 16,
        depth: 3,
    };
    c
}

/// Uniform-random Pendulum transitions, alternately labelled task 0 and 1.
fn replay(steps: usize, rng: &mut ChaCha8Rng) -> Replay {
    let mut env = Pendulum::new();
    let mut replay = Replay::new(3, 1, steps);
    let mut obs = env.reset(0).unwrap();
    for i in 0..steps {
        let action = [rng.random_range(-1.0f32..1.0)];
        let s = env.step(&action).unwrap();
        let end = s.terminated || s.truncated;
        replay.push(Transition {
            obs: &obs,
            action: &action,
            reward: s.reward as f32,
            next_obs: &s.obs,
            terminated: s.terminated,
            episode_end: end,
            task: (i % 2) as u32,
        });
        obs = if end {
            env.reset(i as u64 + 1).unwrap()
        } else {
            s.obs
        };
    }
    replay
}

/// Seed `g`'s block of every population tensor (each is `G` equal blocks along its first
/// axis, Adam's flat moments too: they are per parameter).
fn seed_block(population: &[NamedTensor], g: usize) -> Vec<(String, Vec<f32>)> {
    population
        .iter()
        .map(|t| {
            let n = t.values.len() / SEEDS;
            (t.path.clone(), t.values[g * n..(g + 1) * n].to_vec())
        })
        .collect()
}

/// Three seeds (two tasks each, two critics, per-seed gradient clipping) updated together
/// for 40 steps, and the same three seeds as separate agents on the same batches and noise:
/// every parameter, target critic, temperature and Adam moment of seed `g` within
/// `1e-5 + 1e-4 |p|` of agent `g`'s at steps 1, 10, 20, 30 and 40, and each seed's losses,
/// α, entropy, value and gradient norm within `1e-4` relative at every step. Clipping must
/// engage on some (seed, step) pairs and not on others, and the seeds must differ (else
/// the comparison would not tell seeds apart). Observed on flex: Ps⁺ and β-KL bit for bit,
/// C51 within 0.007 of the tolerance (the seeds' gradient norms are summed in another
/// order); clipping on 47–69 of the 120 seed-steps.
#[test]
fn a_population_trains_each_seed_as_its_separate_run_does() {
    let spec = Pendulum::new().spec().clone();
    let data = replay(800, &mut ChaCha8Rng::seed_from_u64(1));
    // Clipped at about the median critic gradient norm of unclipped runs of this test, so
    // that clipping engages on some seeds' steps and not on others.
    for (rule, clip) in [("psplus", 0.003), ("c51", 0.013), ("psplus-beta", 1.8)] {
        let mut c = config(rule);
        c.agent.grad_clip_norm = Some(clip);
        let mut pop_rngs: Vec<_> = (0..SEEDS)
            .map(|g| ChaCha8Rng::seed_from_u64(30 + g as u64))
            .collect();
        let mut sep_rngs = pop_rngs.clone();
        let mut population =
            Agent::population(&c.agent, &spec, &TASKS, &Device::flex(), &mut pop_rngs).unwrap();
        let mut separate: Vec<Agent> = sep_rngs
            .iter_mut()
            .map(|rng| Agent::new(&c.agent, &spec, &TASKS, &Device::flex(), rng).unwrap())
            .collect();
        assert_eq!(population.seeds, SEEDS);
        let mut sampler = ChaCha8Rng::seed_from_u64(2);
        let (mut worst, mut clipped) = (0.0f64, 0);
        for step in 1..=40 {
            let batches: Vec<_> = (0..SEEDS)
                .map(|_| data.sample(16, 1, &mut sampler))
                .collect();
            let stats = population
                .update_population(&batches, &mut pop_rngs)
                .unwrap();
            for (g, agent) in separate.iter_mut().enumerate() {
                let want = agent.update(&batches[g], &mut sep_rngs[g]).unwrap();
                close_stats(&stats[g], &want, &format!("{rule} step {step} seed {g}"));
                clipped += usize::from(want.critic_grad_norm > clip);
            }
            if step == 1 || step % 10 == 0 {
                let all = population.snapshot();
                for (g, agent) in separate.iter().enumerate() {
                    let want = agent.snapshot();
                    let got = seed_block(&all, g);
                    assert_eq!(got.len(), want.len(), "{rule}: tensor count");
                    for ((path, got), want) in got.iter().zip(&want) {
                        assert_eq!(path, &want.path, "{rule}: tensor order");
                        assert_eq!(got.len(), want.values.len(), "{rule} {path}: size");
                        for (i, (&u, &v)) in got.iter().zip(&want.values).enumerate() {
                            let (u, v) = (f64::from(u), f64::from(v));
                            let err = (u - v).abs() / (1e-5 + 1e-4 * v.abs());
                            worst = worst.max(err);
                            assert!(
                                err <= 1.0,
                                "{rule} step {step} seed {g} {path}[{i}]: {u} vs {v}"
                            );
                        }
                    }
                }
            }
        }
        eprintln!("{rule}: worst error / tolerance {worst:.2e}, clipped {clipped} of 120");
        assert!(
            clipped > 0 && clipped < 40 * SEEDS,
            "{rule}: clipping engaged on {clipped} of 120 seed-steps"
        );
        let (a, b) = (
            seed_block(&population.snapshot(), 0),
            seed_block(&population.snapshot(), 1),
        );
        assert!(
            a.iter().zip(&b).any(|(x, y)| x.1 != y.1),
            "{rule}: seeds 0 and 1 are the same agent"
        );
    }
}

fn close_stats(got: &UpdateStats, want: &UpdateStats, what: &str) {
    for (name, u, v) in [
        ("critic loss", got.critic_loss, want.critic_loss),
        ("actor loss", got.actor_loss, want.actor_loss),
        ("temperature", got.temperature, want.temperature),
        ("entropy", got.entropy, want.entropy),
        ("value", got.value, want.value),
        (
            "critic grad norm",
            got.critic_grad_norm,
            want.critic_grad_norm,
        ),
        ("floor fraction", got.floor_fraction, want.floor_fraction),
    ] {
        assert!(
            (u - v).abs() <= 1e-4 * (1e-3 + v.abs()),
            "{what}: {name} {u} vs {v}"
        );
    }
}

/// A population's non-finite value is named with its seed: a NaN in seed 1's batch.
#[test]
fn a_population_names_the_seed_of_a_non_finite_loss() {
    let spec = Pendulum::new().spec().clone();
    let data = replay(200, &mut ChaCha8Rng::seed_from_u64(3));
    let c = config("psplus");
    let mut rngs: Vec<_> = (0..SEEDS)
        .map(|g| ChaCha8Rng::seed_from_u64(g as u64))
        .collect();
    let mut agent = Agent::population(&c.agent, &spec, &TASKS, &Device::flex(), &mut rngs).unwrap();
    let mut sampler = ChaCha8Rng::seed_from_u64(4);
    let mut batches: Vec<_> = (0..SEEDS)
        .map(|_| data.sample(8, 1, &mut sampler))
        .collect();
    batches[1].rewards[3] = f32::NAN;
    let e = agent.update_population(&batches, &mut rngs).unwrap_err();
    assert_eq!(e.tensor, "critic loss (seed 1)");
    let none: &mut [ChaCha8Rng] = &mut [];
    let e = Agent::population(&c.agent, &spec, &TASKS, &Device::flex(), none).err();
    assert_eq!(e.as_deref(), Some("a population needs at least one seed"));
}
