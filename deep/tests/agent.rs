//! The SAC-style agent: loss gradients through a tiny network against finite differences,
//! every rule running hundreds of updates without a non-finite number, and the multitask
//! pieces (task embedding on the unit ball, one temperature per task), and population
//! mode (several seeds in one agent, each as its separate run).

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use successrl_deep::agent::{Agent, RULES, UpdateStats, resolve_rule};
use successrl_deep::config::{Aggregation, Config, MatmulPrecision};
use successrl_deep::env::{EnvSpec, Environment, pendulum::Pendulum};
use successrl_deep::heads::{Rule, Segments, Target};
use successrl_deep::nets::{Mlp, MlpShape, Precision};
use successrl_deep::params::{NamedTensor, first_non_finite, load, snapshot};
use successrl_deep::replay::{Replay, Transition};

fn small_config(rule: &str) -> Config {
    let mut c = Config::preset("pendulum").unwrap();
    c.agent.rule = rule.parse().unwrap();
    c.agent.batch_size = 32;
    c.agent.actor = MlpShape::residual(16, 3);
    c.agent.critic = MlpShape::residual(16, 3);
    c
}

/// Pendulum transitions labelled task `i % dims.len()`, their actions padded to the
/// widest task (`max dims`): task `t` draws its first `dims[t]` action values (the first
/// one drives the pendulum) and leaves the padding at 0, as TD-MPC2's data does.
fn padded_replay(steps: usize, dims: &[usize], rng: &mut ChaCha8Rng) -> (Replay, EnvSpec) {
    let width = *dims.iter().max().unwrap();
    let mut env = Pendulum::new();
    let mut spec = env.spec().clone();
    spec.action_dim = width;
    let mut replay = Replay::new(3, width, steps);
    let mut obs = env.reset(0).unwrap();
    for i in 0..steps {
        let task = i % dims.len();
        let action: Vec<f32> = (0..width)
            .map(|k| {
                if k < dims[task] {
                    rng.random_range(-1.0f32..1.0)
                } else {
                    0.0
                }
            })
            .collect();
        let s = env.step(&action[..1]).unwrap();
        let end = s.terminated || s.truncated;
        replay.push(Transition {
            obs: &obs,
            action: &action,
            reward: s.reward as f32,
            next_obs: &s.obs,
            terminated: s.terminated,
            episode_end: end,
            task: task as u32,
        });
        obs = if end {
            env.reset(i as u64 + 1).unwrap()
        } else {
            s.obs
        };
    }
    (replay, spec)
}

/// `steps` uniform-random Pendulum transitions (one task).
fn random_replay(steps: usize, rng: &mut ChaCha8Rng) -> Replay {
    padded_replay(steps, &[1], rng).0
}

/// For every rule: the gradient of the mean critic loss (fixed inputs, fixed target)
/// with respect to a sample of a tiny network's parameters, by autodiff and by central
/// differences (h = 1e-2) of the f32 per-row losses summed in f64. Tolerance
/// `2e-2 |g| + 1e-3 max|g|`: the f32 loss rounding divided by 2h is ~1e-3 of the largest
/// gradient at these loss scales.
#[test]
fn critic_gradients_match_finite_differences() {
    let ad = Device::flex().autodiff();
    let spec = Pendulum::new().spec().clone();
    for rule in RULES {
        let head = resolve_rule(&small_config(rule).agent, &spec).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let rows = 16;
        let net = Mlp::new(
            1,
            4,
            head.outputs(),
            MlpShape::residual(8, 3),
            Precision::F32,
            &mut rng,
            &ad,
        );
        let x: Vec<f32> = (0..rows * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let x = Tensor::<2>::from_data(TensorData::new(x, [rows, 4]), &Device::flex());
        // Targets from a second random network's outputs at the same inputs.
        let other = Mlp::new(
            1,
            4,
            head.outputs(),
            MlpShape::residual(8, 3),
            Precision::F32,
            &mut rng,
            &Device::flex(),
        );
        let other = scale_outputs(other, 300.0);
        let reward: Vec<f32> = (0..rows).map(|_| rng.random_range(-16.0..0.0)).collect();
        let segments = Segments {
            rewards: Tensor::<1>::from_data(TensorData::new(reward, [rows]), &Device::flex())
                .unsqueeze_dim(1),
            mask: Tensor::ones([rows, 1], &Device::flex()),
            terminal: Tensor::zeros([rows], &Device::flex()),
        };
        let target = head.target(&segments, head.next(other.forward_rows(x.clone())));
        let loss_of = |net: &Mlp| head.loss(net.forward_rows(x.clone()), &target);
        // The finite differences sum the per-row f32 losses in f64.
        let mean_loss = |net: &Mlp| {
            let rows: Vec<f32> = loss_of(net).inner().into_data().try_into_vec().unwrap();
            rows.iter().map(|&l| f64::from(l)).sum::<f64>() / rows.len() as f64
        };

        let grads = loss_of(&net).mean().backward();
        let params = snapshot(&net);
        let autodiff: Vec<Vec<f32>> = (0..params.len())
            .map(|i| grad_of(&net, i, &grads))
            .collect();
        let scale = autodiff
            .iter()
            .flatten()
            .fold(0.0f64, |m, g| m.max(f64::from(g.abs())));
        let mut checked = 0;
        for (i, p) in params.iter().enumerate() {
            for j in (0..p.values.len()).step_by(p.values.len().div_ceil(3)) {
                let h = 1e-2f32;
                let at = |delta: f32| {
                    let mut moved = params.clone();
                    moved[i].values[j] += delta;
                    mean_loss(&load(net.clone(), &moved).unwrap())
                };
                let fd = (at(h) - at(-h)) / (2.0 * f64::from(h));
                let g = f64::from(autodiff[i][j]);
                let tol = 2e-2 * g.abs() + 1e-3 * scale;
                assert!(
                    (fd - g).abs() <= tol,
                    "{rule}: {} [{j}]: autodiff {g:e}, finite difference {fd:e} (largest gradient {scale:e})",
                    p.path
                );
                checked += 1;
            }
        }
        assert!(checked > 20, "{rule}: checked {checked} parameters");
    }
}

/// Scales a network's output layer so its "next-state" outputs are spread out.
fn scale_outputs(net: Mlp, k: f32) -> Mlp {
    let mut params = snapshot(&net);
    let n = params.len();
    for p in &mut params[n - 2..] {
        p.values.iter_mut().for_each(|v| *v *= k);
    }
    load(net, &params).unwrap()
}

fn grad_of(net: &Mlp, index: usize, grads: &burn::tensor::Gradients) -> Vec<f32> {
    struct Pick<'a> {
        index: usize,
        seen: usize,
        grads: &'a burn::tensor::Gradients,
        out: Vec<f32>,
    }
    impl burn::module::ModuleVisitor for Pick<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if self.seen == self.index {
                let g = param.val().grad(self.grads).expect("a gradient");
                self.out = g.into_data().try_into_vec().unwrap();
            }
            self.seen += 1;
        }
    }
    let mut pick = Pick {
        index,
        seen: 0,
        grads,
        out: Vec::new(),
    };
    net.visit(&mut pick);
    pick.out
}

#[test]
fn every_rule_runs_300_updates_without_non_finite_values() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let replay = random_replay(1000, &mut rng);
    let spec = Pendulum::new().spec().clone();
    for rule in RULES {
        let config = small_config(rule);
        let mut agent = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
        let before = snapshot(&agent.online);
        let mut floor = 0.0;
        for step in 0..300 {
            let batch = replay.sample(32, config.agent.n_step, &mut rng);
            let stats = agent
                .update(&batch, &mut rng)
                .unwrap_or_else(|e| panic!("{rule} step {step}: {e}"));
            for (name, v) in [
                ("critic loss", stats.critic_loss),
                ("actor loss", stats.actor_loss),
                ("temperature", stats.temperature),
                ("entropy", stats.entropy),
                ("value", stats.value),
                ("grad norm", stats.critic_grad_norm),
            ] {
                assert!(v.is_finite(), "{rule} step {step}: {name} = {v}");
            }
            floor = stats.floor_fraction;
        }
        for (part, path) in [
            ("actor", first_non_finite(&agent.actor)),
            ("critic", first_non_finite(&agent.online)),
            ("target", first_non_finite(&agent.target)),
        ] {
            assert_eq!(path, None, "{rule}: non-finite {part} parameter");
        }
        assert_ne!(
            before,
            snapshot(&agent.online),
            "{rule}: the critic did not move"
        );
        if rule == "psplus-beta" {
            // Section 5.2's observation: ν* sits at the floor for essentially all rows.
            assert!(floor > 0.9, "β-KL floor fraction {floor}");
        }
    }
}

#[test]
fn multitask_embeddings_stay_on_the_unit_ball_with_one_temperature_per_task() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Three tasks, one per third of the data, with different action dimensions.
    let (replay, spec) = padded_replay(600, &[1, 2, 4], &mut rng);
    let config = small_config("psplus");
    let mut agent =
        Agent::new(&config.agent, &spec, &[1, 2, 4], &Device::flex(), &mut rng).unwrap();
    assert_eq!(agent.target_entropy, vec![-0.5, -1.0, -2.0]);
    for _ in 0..100 {
        let batch = replay.sample(32, 1, &mut rng);
        agent.update(&batch, &mut rng).unwrap();
    }
    let alphas: Vec<f32> = agent
        .temperature
        .log_alpha
        .val()
        .into_data()
        .try_into_vec()
        .unwrap();
    assert_eq!(alphas.len(), 3);
    assert!(
        alphas[0] != alphas[1] && alphas[1] != alphas[2],
        "per-task temperatures {alphas:?}"
    );
    let embedding = agent
        .online
        .embedding
        .as_ref()
        .expect("multitask agents embed tasks");
    let tasks = Tensor::<1, burn::tensor::Int>::from_data(
        TensorData::new(vec![0i64, 1, 2], [3]),
        &agent.train_device,
    );
    let e = embedding.lookup(tasks).inner();
    let norms: Vec<f32> = e
        .square()
        .sum_dim(1)
        .sqrt()
        .into_data()
        .try_into_vec()
        .unwrap();
    assert!(
        norms.iter().all(|n| *n <= 1.0 + 1e-6),
        "embedding norms {norms:?}"
    );
    let stored = snapshot(embedding);
    assert_eq!(stored[0].shape, vec![3, 96]);
}

/// A multitask agent's padded action dimensions (Appendix A, TD-MPC2's masks): trained
/// only on a 1-d task of a 3-wide agent, the actor's output columns of the masked
/// dimensions (their means and log σ) never move, its actions there are exactly 0, and the
/// temperature of a task absent from every batch stays at its start while the others move.
#[test]
fn masked_action_dimensions_get_no_gradient_and_absent_tasks_keep_their_temperature() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let dims = [1, 3, 2];
    let (mut replay, spec) = padded_replay(400, &dims, &mut rng);
    // Only task 0 (one action dimension of three) and task 1 in the data; no task 2.
    for t in replay.task.iter_mut() {
        *t = u32::from(*t == 1);
    }
    let config = small_config("psplus");
    let mut agent = Agent::new(&config.agent, &spec, &dims, &Device::flex(), &mut rng).unwrap();
    let output = |agent: &Agent| -> NamedTensor {
        let mut layers: Vec<NamedTensor> = agent
            .snapshot()
            .into_iter()
            .filter(|t| t.path.starts_with("actor/") && t.path.contains("output"))
            .collect();
        layers.retain(|t| t.path.ends_with("weight"));
        assert_eq!(layers.len(), 1, "one actor output layer");
        layers.remove(0)
    };
    let log_alpha = |agent: &Agent| -> Vec<f32> {
        agent
            .temperature
            .log_alpha
            .val()
            .into_data()
            .try_into_vec()
            .unwrap()
    };
    let before = (output(&agent), log_alpha(&agent));
    let only_task0: Vec<usize> = (0..replay.len).filter(|&i| replay.task[i] == 0).collect();
    assert!(!only_task0.is_empty());
    let mut task0 = Replay::new(3, 3, only_task0.len());
    for i in only_task0 {
        task0.push(Transition {
            obs: &replay.obs[i * 3..i * 3 + 3],
            action: &replay.action[i * 3..i * 3 + 3],
            reward: replay.reward[i],
            next_obs: &replay.next_obs[i * 3..i * 3 + 3],
            terminated: replay.terminated[i],
            episode_end: true,
            task: 0,
        });
    }
    for _ in 0..30 {
        let batch = task0.sample(16, 1, &mut rng);
        agent.update(&batch, &mut rng).unwrap();
    }
    let after = output(&agent);
    let [width, columns] = [after.shape[1], after.shape[2]];
    assert_eq!(columns, 6, "(μ, log σ) for 3 dimensions");
    let column = |t: &NamedTensor, c: usize| -> Vec<f32> {
        (0..width).map(|r| t.values[r * columns + c]).collect()
    };
    for c in [0, 3] {
        assert_ne!(
            column(&after, c),
            column(&before.0, c),
            "task 0's own dimension learns"
        );
    }
    for c in [1, 2, 4, 5] {
        assert_eq!(
            column(&after, c),
            column(&before.0, c),
            "masked column {c} moved"
        );
    }
    let action = agent.act(&[0.1, 0.2, 0.3], 0, &mut rng);
    assert_eq!(&action[1..], &[0.0, 0.0], "{action:?}");
    assert!(action[0] != 0.0);
    let mode = agent.act_deterministic(&[0.1, 0.2, 0.3], 2);
    assert_eq!(mode[2], 0.0, "task 2 acts in two dimensions: {mode:?}");

    // Now tasks 0 and 1: their temperatures move, task 2's does not.
    for _ in 0..30 {
        let batch = replay.sample(16, 1, &mut rng);
        agent.update(&batch, &mut rng).unwrap();
    }
    let alphas = log_alpha(&agent);
    assert_ne!(alphas[0], before.1[0]);
    assert_ne!(alphas[1], before.1[1]);
    assert_eq!(alphas[2], before.1[2], "task 2 was in no batch: {alphas:?}");
    let e = Agent::new(&config.agent, &spec, &[1, 4], &Device::flex(), &mut rng).err();
    assert!(e.unwrap().contains("1..=3"));
}

#[test]
fn beta_rule_refuses_n_step_targets() {
    let mut c = small_config("psplus-beta");
    c.agent.n_step = 4;
    let err = c.validate().unwrap_err();
    assert!(err.contains("agent.n_step") && err.contains("A.4"), "{err}");
}

#[test]
fn unknown_rules_are_named() {
    // A rule is a name the config reads (the agent is never built with another).
    let err = "q-learning"
        .parse::<successrl_deep::config::RuleName>()
        .unwrap_err();
    assert!(
        err.contains("q-learning") && err.contains("two-hot"),
        "{err}"
    );
    let text = "[agent]\nrule = \"q-learning\"\n";
    let err = Config::preset("pendulum")
        .unwrap()
        .with_overrides(text, "o.toml")
        .unwrap_err();
    assert!(
        err.contains("o.toml: agent.rule") && err.contains("q-learning") && !err.contains('\n'),
        "{err}"
    );
}

/// The two-hot critic (Section 5.4's lossless-binning control): its atoms span the range
/// HL-Gauss bins (the value range `[−R₋, R₊]/(1 − γ)`), the critic has `agent.bins`
/// outputs, and the value readout is `Σ_k p_k z_k`, `p = softmax` of the outputs, here
/// computed in f64 from the reward bounds alone.
#[test]
fn two_hot_reads_out_the_expected_atom() {
    let spec = Pendulum::new().spec().clone();
    let config = small_config("two-hot");
    let mut hl = config.clone();
    hl.agent.rule = "hl-gauss".parse().unwrap();
    let (lo, hi) = match resolve_rule(&hl.agent, &spec).unwrap().rule {
        Rule::HlGauss { support, .. } => (support.lo, support.hi),
        other => panic!("{other:?}"),
    };
    let (gamma, bins) = (config.agent.gamma, config.agent.bins);
    let want = [spec.reward_range.lo, spec.reward_range.hi].map(|r| r / (1.0 - gamma));
    assert_eq!([lo, hi], want);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let agent = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
    match agent.head.rule {
        Rule::TwoHot { support } => assert_eq!((support.lo, support.hi), (lo, hi)),
        other => panic!("{other:?}"),
    }
    let rows = 64;
    let draw = |n: usize, scale: f32, rng: &mut ChaCha8Rng| {
        let v: Vec<f32> = (0..rows * n)
            .map(|_| scale * rng.random_range(-1.0f32..1.0))
            .collect();
        Tensor::<2>::from_data(TensorData::new(v, [rows, n]), &agent.train_device)
    };
    let (obs, action) = (
        draw(spec.obs_dim, 1.0, &mut rng),
        draw(spec.action_dim, 1.0, &mut rng),
    );
    let out = agent.online.critic.forward(obs, action);
    assert_eq!(out[0].dims(), [rows, bins]);
    // Logits in ±4, every 4th row peaked at one atom (its readout near that atom).
    let mut logits: Vec<f32> = draw(bins, 4.0, &mut rng)
        .into_data()
        .try_into_vec()
        .unwrap();
    for (b, row) in logits.chunks_mut(bins).enumerate().step_by(4) {
        row[(b * 7) % bins] += 20.0;
    }
    let out = Tensor::<2>::from_data(TensorData::new(logits.clone(), [rows, bins]), &agent.device);
    let got: Vec<f32> = agent.head.value(out).into_data().try_into_vec().unwrap();
    let atom = |k: usize| lo + k as f64 * (hi - lo) / (bins - 1) as f64;
    for (b, (row, v)) in logits.chunks(bins).zip(&got).enumerate() {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let w: Vec<f64> = row.iter().map(|&z| f64::from(z - max).exp()).collect();
        let total: f64 = w.iter().sum();
        let expected: f64 = w.iter().enumerate().map(|(k, w)| w / total * atom(k)).sum();
        let err = (f64::from(*v) - expected).abs();
        assert!(
            err <= 1e-5 * (hi - lo),
            "row {b}: readout {v}, Σ p_k z_k = {expected}"
        );
        if b % 4 == 0 {
            let peak = atom((b * 7) % bins);
            assert!(
                (expected - peak).abs() < 1e-3 * (hi - lo),
                "row {b}: {expected} vs {peak}"
            );
        }
    }
}

#[test]
fn targets_are_finite_for_every_rule_at_terminal_rows() {
    // A terminal flag must mask whatever the target network says (here NaN outputs).
    let spec = Pendulum::new().spec().clone();
    for rule in RULES {
        let head = resolve_rule(&small_config(rule).agent, &spec).unwrap();
        let rows = 4;
        let dev = Device::flex();
        let segments = Segments {
            rewards: Tensor::full([rows, 1], -3.0, &dev),
            mask: Tensor::ones([rows, 1], &dev),
            terminal: Tensor::ones([rows], &dev),
        };
        let next = head.next(Tensor::full([rows, head.outputs()], f32::NAN, &dev));
        let values: Vec<f32> = match head.target(&segments, next) {
            Target::Scalar(y) => y.into_data().try_into_vec().unwrap(),
            Target::Probs(p) => p.into_data().try_into_vec().unwrap(),
            Target::Beta { alpha, beta, .. } => Tensor::cat(vec![alpha, beta], 0)
                .into_data()
                .try_into_vec()
                .unwrap(),
        };
        assert!(values.iter().all(|v| v.is_finite()), "{rule}: {values:?}");
    }
}

#[test]
fn a_non_finite_parameter_is_found_and_named() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let spec = Pendulum::new().spec().clone();
    let config = small_config("td");
    let mut agent = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
    assert_eq!(agent.first_non_finite_parameter(), None);
    let mut tensors = agent.snapshot();
    let i = tensors
        .iter()
        .position(|t| t.path.starts_with("online/") && t.path.ends_with("output.bias"))
        .unwrap();
    tensors[i].values[0] = f32::INFINITY;
    let name = tensors[i].path.clone();
    agent.restore(tensors, agent.adam_steps()).unwrap();
    assert_eq!(agent.first_non_finite_parameter(), Some(name));
}

/// Sets every temperature of `agent` to +∞.
fn infinite_temperature(agent: &mut Agent) {
    let mut tensors = agent.snapshot();
    for t in tensors
        .iter_mut()
        .filter(|t| t.path.starts_with("temperature/"))
    {
        t.values.fill(f32::INFINITY);
    }
    agent.restore(tensors, agent.adam_steps()).unwrap();
}

/// A non-finite value is found in the update's one read and named in update order: a NaN
/// reward makes the critic loss the first; an infinite temperature (the critic targets do
/// not bootstrap the entropy) leaves the critic step finite and makes the actor loss the
/// first.
#[test]
fn non_finite_losses_are_named_in_update_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let replay = random_replay(200, &mut rng);
    let spec = Pendulum::new().spec().clone();
    for rule in ["psplus", "c51"] {
        let config = small_config(rule);
        let new_agent = |rng: &mut ChaCha8Rng| {
            Agent::new(&config.agent, &spec, &[1], &Device::flex(), rng).unwrap()
        };
        let mut batch = replay.sample(32, 1, &mut rng);
        new_agent(&mut rng).update(&batch, &mut rng).unwrap();
        batch.rewards[3] = f32::NAN;
        let e = new_agent(&mut rng).update(&batch, &mut rng).unwrap_err();
        assert_eq!((e.rule, e.tensor.as_str()), (rule, "critic loss"));
        batch.rewards[3] = 0.0;
        let mut agent = new_agent(&mut rng);
        infinite_temperature(&mut agent);
        let e = agent.update(&batch, &mut rng).unwrap_err();
        assert_eq!(e.tensor, "actor loss", "{rule}");
    }
}

/// SAC's soft target (`agent.bootstrap_entropy`): with an infinite temperature the
/// target's entropy bonus `−α log π(a'|s')` is infinite, so the critic loss — not the
/// actor loss, as without the option — is the first non-finite value; `min` aggregation
/// with it trains TD finitely, and rules whose targets are not in return units refuse.
#[test]
fn bootstrapped_entropy_enters_the_critic_target() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let replay = random_replay(200, &mut rng);
    let spec = Pendulum::new().spec().clone();
    let mut config = small_config("td");
    config.agent.bootstrap_entropy = true;
    config.agent.critic_aggregation = Aggregation::Min;
    let batch = replay.sample(32, 1, &mut rng);
    let mut agent = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
    for _ in 0..50 {
        let stats = agent
            .update(&replay.sample(32, 1, &mut rng), &mut rng)
            .unwrap();
        assert!(stats.critic_loss.is_finite() && stats.actor_loss.is_finite());
    }
    infinite_temperature(&mut agent);
    let e = agent.update(&batch, &mut rng).unwrap_err();
    assert_eq!(e.tensor, "critic loss");

    for rule in ["psplus", "psplus-log", "c51", "psplus-beta"] {
        let mut c = small_config(rule);
        c.agent.bootstrap_entropy = true;
        c.agent.n_step = 1;
        let e = resolve_rule(&c.agent, &spec).unwrap_err();
        assert!(
            e.contains("agent.bootstrap_entropy") && e.contains(rule),
            "{e}"
        );
    }
}

/// `agent.capture_update` on a backend without graphs (the CPU): the recording is refused
/// at the update after `capture::UPDATES_BEFORE_RECORDING` eager ones, the state from
/// before the attempt is restored and the agent goes on eagerly — bit for bit the same
/// parameters, Adam moments and step counts as an agent that never tried.
#[test]
fn capture_update_without_graph_support_changes_nothing() {
    // The recording is tried, and one eager update follows the fallback.
    const UPDATES: usize = successrl_deep::capture::UPDATES_BEFORE_RECORDING + 2;
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let replay = random_replay(300, &mut rng);
    let spec = Pendulum::new().spec().clone();
    let mut config = small_config("c51");
    let run = |capture: bool, config: &mut Config| {
        config.agent.capture_update = capture;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut agent = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
        for _ in 0..UPDATES {
            let batch = replay.sample(32, 1, &mut rng);
            agent.update(&batch, &mut rng).unwrap();
        }
        (agent.snapshot(), agent.adam_steps())
    };
    let eager = run(false, &mut config);
    let captured = run(true, &mut config);
    assert_eq!(eager.1, [UPDATES as u64; 3]);
    assert!(eager == captured, "the fallback changed the update");
}

/// An update launched, the next batch drawn while it runs, then its results read
/// (`Agent::launch` / `Agent::finish`, as the training loop issues updates) gives bit for
/// bit the parameters and statistics of updating one step at a time: the generator's
/// draws come in the same order. Negative control: drawing the next batch before the
/// noise (the order the launch keeps) moves the parameters.
#[test]
fn launching_then_drawing_then_finishing_is_updating_step_by_step() {
    const UPDATES: usize = 6;
    let replay = random_replay(300, &mut ChaCha8Rng::seed_from_u64(20));
    let spec = Pendulum::new().spec().clone();
    let config = small_config("psplus");
    let agent = || {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let agent = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
        (agent, rng)
    };
    let (mut one, mut rng) = agent();
    let stepwise: Vec<UpdateStats> = (0..UPDATES)
        .map(|_| {
            let batch = replay.sample(32, 1, &mut rng);
            one.update(&batch, &mut rng).unwrap()
        })
        .collect();
    let (mut two, mut rng) = agent();
    let mut overlapped = Vec::new();
    let mut batch = replay.sample(32, 1, &mut rng);
    let mut in_flight = two.launch(&batch, &mut rng);
    for k in 1..=UPDATES {
        if k < UPDATES {
            batch = replay.sample(32, 1, &mut rng);
        }
        overlapped.extend(two.finish(in_flight).unwrap());
        if k == UPDATES {
            break;
        }
        in_flight = two.launch(&batch, &mut rng);
    }
    assert_eq!(stepwise, overlapped);
    assert!(
        one.snapshot() == two.snapshot(),
        "the overlap changed the update"
    );
    // The control: batches drawn ahead of the noise of the update before them.
    let (mut three, mut rng) = agent();
    let batches: Vec<_> = (0..UPDATES)
        .map(|_| replay.sample(32, 1, &mut rng))
        .collect();
    for batch in &batches {
        three.update(batch, &mut rng).unwrap();
    }
    assert!(
        one.snapshot() != three.snapshot(),
        "the control did not move"
    );
}

/// bf16 matrix products (Appendix A.2's forward pass, `agent.matmul_precision = "bf16"`)
/// compute the f32 update up to bf16 rounding: from the same initial weights with the same
/// batches and noise, after 50 updates the bf16 parameters lie within 10% of the distance
/// the f32 ones travelled (observed: 1.0% Ps⁺, 2.1% C51) and the mean critic loss of the
/// last 12 updates agrees within 1%. Negative control: another initial seed ends 17–25×
/// that distance away. (Over longer runs the two trajectories separate like any two
/// perturbed runs: 38% at 200 updates, 52% at 400, for Ps⁺.)
#[test]
fn bf16_matmuls_track_the_f32_update() {
    let replay = random_replay(1000, &mut ChaCha8Rng::seed_from_u64(11));
    let spec = Pendulum::new().spec().clone();
    for rule in ["psplus", "c51"] {
        let run = |precision: MatmulPrecision, init: u64| {
            let mut config = small_config(rule);
            config.agent.matmul_precision = precision;
            let mut rng = ChaCha8Rng::seed_from_u64(init);
            let mut agent =
                Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
            let weights = |agent: &Agent| -> Vec<f64> {
                agent
                    .snapshot()
                    .into_iter()
                    .filter(|t| t.path.starts_with("actor/") || t.path.starts_with("online/"))
                    .flat_map(|t| t.values)
                    .map(f64::from)
                    .collect()
            };
            let start = weights(&agent);
            let mut data = ChaCha8Rng::seed_from_u64(12);
            let mut losses = Vec::new();
            for _ in 0..50 {
                let batch = replay.sample(32, config.agent.n_step, &mut data);
                losses.push(agent.update(&batch, &mut data).unwrap().critic_loss);
            }
            let late = losses[38..].iter().sum::<f64>() / 12.0;
            (start, weights(&agent), late)
        };
        let dist = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (start, f32_end, f32_loss) = run(MatmulPrecision::F32, 1);
        let (_, bf16_end, bf16_loss) = run(MatmulPrecision::Bf16, 1);
        let travelled = dist(&f32_end, &start);
        let apart = dist(&bf16_end, &f32_end);
        assert!(
            apart < 0.1 * travelled,
            "{rule}: bf16 ends {apart:.4} from f32, which travelled {travelled:.4}"
        );
        let rel = (bf16_loss - f32_loss).abs() / f32_loss.abs();
        assert!(
            rel < 0.01,
            "{rule}: late critic loss {bf16_loss} vs {f32_loss}"
        );
        let (_, other_end, _) = run(MatmulPrecision::F32, 2);
        assert!(
            dist(&other_end, &f32_end) > 4.0 * travelled,
            "{rule}: the control must be far"
        );
    }
}

// Population mode: several seeds trained in one agent, each seed's networks a
// block of one batched network, are the agents their separate runs would train.

const SEEDS: usize = 3;
/// Two tasks with different target entropies (−0.5 and −1), so a seed reading another
/// task's (or seed's) row would show.
const TASKS: [usize; 2] = [1, 2];

/// [`small_config`] with two critics, so each seed has an ensemble.
fn population_config(rule: &str) -> Config {
    let mut c = small_config(rule);
    c.agent.critics = 2;
    c
}

/// [`padded_replay`] of tasks alternately 0 and 1, with [`TASKS`]' action dimensions.
fn two_task_replay(steps: usize, rng: &mut ChaCha8Rng) -> (Replay, EnvSpec) {
    padded_replay(steps, &TASKS, rng)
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
    let (data, spec) = two_task_replay(800, &mut ChaCha8Rng::seed_from_u64(1));
    // Clipped at about the median critic gradient norm of unclipped runs of this test, so
    // that clipping engages on some seeds' steps and not on others.
    for (rule, clip) in [("psplus", 0.003), ("c51", 0.013), ("psplus-beta", 1.8)] {
        let mut c = population_config(rule);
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
    let (data, spec) = two_task_replay(200, &mut ChaCha8Rng::seed_from_u64(3));
    let c = population_config("psplus");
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

/// `agent.critic_output_init = "value-zero"` starts every rule's critic at `V = 0`, where
/// TD's starts: on the pendulum (rewards ≤ 0) that is success 1, against Ps⁺'s 0.5 from
/// its own draw; the β-KL critic refuses it. Read through each rule's own success readout,
/// on random states and actions.
#[test]
fn a_value_zero_start_puts_every_critic_at_v_0() {
    let spec = Pendulum::new().spec().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let rows = 64;
    let obs: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
    let actions: Vec<f32> = (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect();
    for rule in RULES {
        let mut config = small_config(rule);
        config.agent.critic_output_init = Some(successrl_deep::config::OutputInit::ValueZero);
        let made = Agent::new(&config.agent, &spec, &[1], &Device::flex(), &mut rng);
        if rule == "psplus-beta" {
            let e = made.err().expect("β-KL refuses the start");
            assert!(e.contains("critic_output_init"), "{e}");
            continue;
        }
        let agent = made.unwrap();
        let p = agent.critic_success(&obs, &actions, 0);
        // Within a bin (about 2 points here) of 1; Ps⁺'s logit is clamped at 1 − 1e-3.
        let worst = p.iter().map(|p| (1.0 - p).abs()).fold(0.0, f64::max);
        assert!(worst < 0.03, "{rule}: {worst}");
        let mut plain = small_config(rule);
        plain.agent.critic_output_init = None;
        let drawn = Agent::new(&plain.agent, &spec, &[1], &Device::flex(), &mut rng).unwrap();
        let mean = drawn.critic_success(&obs, &actions, 0).iter().sum::<f64>() / rows as f64;
        if rule.starts_with("psplus") {
            assert!((mean - 0.5).abs() < 0.05, "{rule}'s own start {mean}");
        }
    }
}
