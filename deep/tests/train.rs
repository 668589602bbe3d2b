//! The training loop end to end on the native Pendulum (CPU, flex backend): same seed ⇒
//! same run, a killed-and-resumed run bit-identical to an uninterrupted one, the offline
//! protocols, the non-finite stop, and learning (TD and Ps⁺ beat a random policy).

use burn::tensor::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fs;
use std::path::Path;
use successrl_deep::checkpoint::read_tensors;
use successrl_deep::config::Config;
use successrl_deep::env::{Environment, pendulum::Pendulum};
use successrl_deep::nets::MlpShape;
use successrl_deep::train::{RunSpec, run};

fn spec(rule: &str, steps: usize, out: &Path) -> RunSpec {
    let mut config = Config::preset("pendulum").unwrap();
    config.agent.rule = rule.parse().unwrap();
    config.agent.batch_size = 32;
    config.agent.actor = MlpShape::residual(16, 3);
    config.agent.critic = MlpShape::residual(16, 3);
    let t = &mut config.train;
    t.total_steps = steps;
    t.random_steps = 100;
    t.eval_every = 100;
    t.eval_episodes = 1;
    t.checkpoint_every = 150;
    RunSpec {
        config,
        env: "pendulum".into(),
        env_options: Default::default(),
        seed: 3,
        out: out.to_path_buf(),
        device: Device::flex(),
        stop_after: None,
    }
}

/// The reproducible part of a run: every checkpoint file and the metrics without the
/// wall-clock column.
fn record(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = ["tensors.bin", "replay.bin", "state.json"]
        .iter()
        .map(|f| {
            (
                f.to_string(),
                fs::read(out.join("checkpoint").join(f)).unwrap(),
            )
        })
        .collect();
    let csv = fs::read_to_string(out.join("metrics.csv")).unwrap();
    let rows: Vec<String> = csv
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect();
    files.push(("metrics.csv".into(), rows.join("\n").into_bytes()));
    files
}

/// Asserts two runs' records are byte-identical, naming the first differing file and,
/// for the tensors, the first differing tensor.
fn assert_same_record(a: &Path, b: &Path, what: &str) {
    for ((name, x), (_, y)) in record(a).iter().zip(record(b)) {
        if *x == y {
            continue;
        }
        let detail = if name == "tensors.bin" {
            let ta = read_tensors(&a.join("checkpoint/tensors.bin")).unwrap();
            let tb = read_tensors(&b.join("checkpoint/tensors.bin")).unwrap();
            ta.iter()
                .zip(&tb)
                .find(|(p, q)| p != q)
                .map(|(p, q)| format!("first differing tensor {} / {}", p.path, q.path))
                .unwrap_or_else(|| format!("{} vs {} tensors", ta.len(), tb.len()))
        } else {
            format!(
                "\n{}\n---\n{}",
                String::from_utf8_lossy(x),
                String::from_utf8_lossy(&y)
            )
        };
        panic!("{what}: {name} differs {detail}");
    }
}

#[test]
fn same_seed_same_run() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(&spec("psplus", 300, &a), false, &mut |_| {}).unwrap();
    run(&spec("psplus", 300, &b), false, &mut |_| {}).unwrap();
    assert_same_record(&a, &b, "seed 3 twice");
    let mut other = spec("psplus", 300, &dir.path().join("c"));
    other.seed = 4;
    run(&other, false, &mut |_| {}).unwrap();
    assert_ne!(
        record(&a)[0],
        record(&dir.path().join("c"))[0],
        "seeds 3 and 4 gave the same weights"
    );
}

#[test]
fn killed_and_resumed_run_is_bit_identical() {
    for rule in ["td", "psplus-beta"] {
        let dir = tempfile::tempdir().unwrap();
        let (whole, split) = (dir.path().join("whole"), dir.path().join("split"));
        run(&spec(rule, 420, &whole), false, &mut |_| {}).unwrap();
        // Stop mid-episode and off the checkpoint grid (a kill after the last save is
        // the same as this stop plus lost work the resumed run redoes).
        let mut first = spec(rule, 420, &split);
        first.stop_after = Some(237);
        let s = run(&first, false, &mut |_| {}).unwrap();
        assert_eq!(s.steps, 237);
        let s = run(&spec(rule, 420, &split), true, &mut |_| {}).unwrap();
        assert_eq!(s.steps, 420);
        assert_same_record(&whole, &split, rule);
    }
}

#[test]
fn used_directories_and_mismatched_resumes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    run(&spec("td", 150, dir.path()), false, &mut |_| {}).unwrap();
    let err = run(&spec("td", 150, dir.path()), false, &mut |_| {}).unwrap_err();
    assert!(err.contains("--resume"), "{err}");
    let err = run(&spec("psplus", 300, dir.path()), true, &mut |_| {}).unwrap_err();
    assert!(err.contains("agent.rule = \"td\""), "{err}");
    let mut other = spec("td", 300, dir.path());
    other.seed = 9;
    let err = run(&other, true, &mut |_| {}).unwrap_err();
    assert!(err.contains("seed 3") && err.contains("seed 9"), "{err}");
}

#[test]
fn non_finite_updates_stop_the_run_and_keep_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = spec("psplus", 400, dir.path());
    s.config.agent.learning_rate = 1e30;
    s.config.train.checkpoint_every = 50;
    let err = run(&s, false, &mut |_| {}).unwrap_err();
    assert!(
        err.contains("rule psplus") && err.contains("non-finite"),
        "{err}"
    );
    let step: usize = err["stopped at step ".len()..]
        .split(':')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let failure = fs::read_to_string(dir.path().join("failure.txt")).unwrap();
    assert!(failure.contains(&format!("step {step}")), "{failure}");
    let state: serde_json::Value = serde_json::from_str(
        &fs::read_to_string(dir.path().join("checkpoint/state.json")).unwrap(),
    )
    .unwrap();
    let saved = state["step"].as_u64().unwrap() as usize;
    assert!(
        saved <= step && saved.is_multiple_of(50),
        "checkpoint at {saved}, failure at {step}"
    );
}

#[test]
fn offline_protocols_train_from_a_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("pendulum-random");
    random_dataset(&data, 3);
    for (protocol, online_steps) in [("rlpd", 200), ("offline-online", 100), ("offline", 0)] {
        let out = dir.path().join(protocol);
        let mut s = spec("c51", 200, &out);
        s.config.train.protocol = protocol.parse().unwrap();
        s.config.train.offline_data = Some(data.display().to_string());
        s.config.train.offline_ratio = if protocol == "rlpd" { 0.5 } else { 0.0 };
        s.config.train.offline_steps = 100;
        s.config.train.random_steps = 10;
        run(&s, false, &mut |_| {}).unwrap();
        let state: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(out.join("checkpoint/state.json")).unwrap())
                .unwrap();
        // An offline run steps no environment and has no replay to checkpoint.
        let replay = out.join("checkpoint/replay.bin");
        match online_steps {
            0 => assert!(!replay.exists(), "{protocol}: no replay"),
            _ => {
                let replay = successrl_deep::replay::Replay::load(&replay).unwrap();
                assert_eq!(replay.len, online_steps, "{protocol}: environment steps");
            }
        }
        assert_eq!(state["step"], 200);
        let csv = fs::read_to_string(out.join("metrics.csv")).unwrap();
        let phases: Vec<&str> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap())
            .collect();
        let want = match protocol {
            "rlpd" => vec!["online", "online"],
            "offline-online" => vec!["offline", "online"],
            _ => vec!["offline", "offline"],
        };
        assert_eq!(phases, want, "{protocol}");
    }
    let mut bad = spec("td", 100, &dir.path().join("bad"));
    bad.config.train.protocol = "rlpd".parse().unwrap();
    bad.config.train.offline_data = Some(dir.path().join("missing").display().to_string());
    let err = run(&bad, false, &mut |_| {}).unwrap_err();
    assert!(
        err.contains("missing") && err.contains("not a dataset"),
        "{err}"
    );
}

/// `episodes` uniform-random Pendulum episodes as an offline dataset.
fn random_dataset(out: &std::path::Path, episodes: u64) {
    use successrl_deep::dataset::writer::{Episode, Writer};
    let mut env = Pendulum::new();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut w = Writer::create(out, 3, 1, 1).unwrap();
    for e in 0..episodes {
        let mut obs = env.reset(e).unwrap();
        let (mut actions, mut rewards) = (vec![], vec![]);
        loop {
            let a = [rng.random_range(-1.0f32..1.0)];
            let step = env.step(&a).unwrap();
            obs.extend(&step.obs);
            actions.push(a[0]);
            rewards.push(step.reward);
            if step.truncated || step.terminated {
                break;
            }
        }
        let t = rewards.len();
        let mut truncated = vec![false; t];
        truncated[t - 1] = true;
        w.episode(&Episode {
            observations: &obs,
            actions: &actions,
            rewards: &rewards,
            terminated: &vec![false; t],
            truncated: &truncated,
            task: 0,
        })
        .unwrap();
    }
    w.finish(None, Default::default()).unwrap();
}

/// Mean return of a uniform-random policy over 10 episodes (the baseline).
fn random_policy_return() -> f64 {
    let mut env = Pendulum::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let total: f64 = (0..10)
        .map(|e| {
            env.reset(e).unwrap();
            (0..200)
                .map(|_| env.step(&[rng.random_range(-1.0..1.0)]).unwrap().reward)
                .sum::<f64>()
        })
        .sum();
    total / 10.0
}

/// The learning test: with the shipped Pendulum preset (64×3 networks, batch 128, α₀ =
/// 1e-3) TD and Ps⁺ swing the pendulum up within 8000 steps. Threshold: a mean
/// evaluation return (5 episodes, deterministic actor) above −600, against about −1200
/// for a random policy (−1207.6 here). Measured when written (seed 0): TD −148.5,
/// Ps⁺ −146.1.
#[test]
fn td_and_psplus_learn_pendulum() {
    let random = random_policy_return();
    assert!(random < -900.0, "random policy return {random}");
    for rule in ["td", "psplus"] {
        let dir = tempfile::tempdir().unwrap();
        let mut config = Config::preset("pendulum").unwrap();
        config.agent.rule = rule.parse().unwrap();
        config.train.total_steps = 8000;
        config.train.eval_every = 8000;
        config.train.checkpoint_every = 8000;
        let s = RunSpec {
            config,
            env: "pendulum".into(),
            env_options: Default::default(),
            seed: 0,
            out: dir.path().to_path_buf(),
            device: Device::flex(),
            stop_after: None,
        };
        let summary = run(&s, false, &mut |_| {}).unwrap();
        let ret = summary.last_eval.unwrap().eval_return;
        eprintln!("{rule}: eval return {ret:.1} after 8000 steps (random policy {random:.1})");
        assert!(
            ret > -600.0,
            "{rule}: eval return {ret:.1} after 8000 steps (random {random:.1})"
        );
    }
}

/// `train.calibration_episodes`: after every evaluation the live critic is calibrated
/// (`calibration.csv`), and the last row is exactly what `calibrate` measures on the final
/// checkpoint with the same options; a resumed run keeps the rows it had and adds the
/// same ones an uninterrupted run has.
#[test]
fn calibration_over_training_matches_calibrate_on_the_checkpoint() {
    use successrl_deep::calibration;
    let tmp = tempfile::tempdir().unwrap();
    let (whole, parts) = (tmp.path().join("whole"), tmp.path().join("parts"));
    let mut s = spec("td", 300, &whole);
    s.config.train.calibration_episodes = 1;
    s.config.train.calibration_max_tail_weight = 0.5;
    run(&s, false, &mut |_| {}).unwrap();
    let text = fs::read_to_string(whole.join(successrl_deep::run::files::CALIBRATION)).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let steps: Vec<&str> = rows.iter().map(|r| r[0]).collect();
    assert_eq!(
        steps,
        ["100", "200", "300"],
        "one pooled row per evaluation"
    );

    let loaded = successrl_deep::run::trained::load(&whole, &Device::flex()).unwrap();
    assert_eq!(loaded.step, 300);
    let options = calibration::over_training_options(&s.config.train, 3, 2);
    let c = calibration::calibrate(&loaded, &options, &mut |_, _| {}).unwrap();
    let last = &rows[2];
    assert_eq!(last[2], c.overall.rows.to_string());
    for (k, want) in [(3, c.overall.bias), (4, c.overall.rmse), (5, c.overall.ece)] {
        assert_eq!(
            last[k].parse::<f64>().unwrap(),
            want,
            "column {k}: {last:?}"
        );
    }

    let mut first = spec("td", 300, &parts);
    first.config.train = s.config.train.clone();
    first.stop_after = Some(150);
    run(&first, false, &mut |_| {}).unwrap();
    first.stop_after = None;
    run(&first, true, &mut |_| {}).unwrap();
    assert_eq!(
        fs::read_to_string(parts.join(successrl_deep::run::files::CALIBRATION)).unwrap(),
        text
    );
}
