//! The online multitask loop on native tasks whose rewards differ in scale: every task in
//! its own simulator and its own bounds, scores free of the scale, the critic's gradient
//! read per task, the per-task reward map given to TD as to Ps⁺ (`agent.task_bounds`), a
//! killed run resumed bit-identically.

mod common;

use common::csv_rows;
use std::path::Path;
use successrl_deep::backend::Device;
use successrl_deep::calibration;
use successrl_deep::config::Config;
use successrl_deep::env::pendulum::WORST_REWARD;
use successrl_deep::replay::Replay;
use successrl_deep::task_set::TaskSet;
use successrl_deep::train::{MultitaskSpec, run_tasks};

/// The same pendulum at rewards × 0.01 and × 100: only the scale differs.
const SET: &str = "pendulum-r0.01,pendulum-r100";

fn config(rule: &str) -> Config {
    let mut c = Config::preset("pendulum").unwrap();
    c.agent.rule = rule.parse().unwrap();
    c.agent.batch_size = 32;
    let t = &mut c.train;
    t.total_steps = 240;
    t.random_steps = 100;
    t.eval_every = 120;
    t.checkpoint_every = 120;
    t.eval_episodes = 1;
    c.log.tensorboard = false;
    c
}

fn spec(config: Config, out: &Path, stop_after: Option<usize>) -> MultitaskSpec {
    MultitaskSpec {
        config,
        set: TaskSet::parse("native", SET).unwrap(),
        seed: 5,
        out: out.to_path_buf(),
        device: Device::flex(),
        stop_after,
    }
}

fn num(s: &str) -> f64 {
    s.parse().unwrap()
}

#[test]
fn each_task_keeps_its_own_bounds_and_gets_its_share_of_the_gradient() {
    let tmp = tempfile::tempdir().unwrap();
    let mut replays = Vec::new();
    let mut shares = Vec::new();
    // TD and Ps⁺ with the bounds they take by default (raw rewards for TD, each task in
    // its own bounds for Ps⁺), then TD on the per-task map (the control arm).
    // TD on the per-task map into a unit range (`agent.task_range`) last.
    let arms = [
        ("td", "td"),
        ("psplus", "psplus"),
        ("td-per-task", "td"),
        ("td-unit", "td"),
    ];
    for (arm, rule) in arms {
        let out = tmp.path().join(arm);
        let mut c = config(rule);
        if arm.starts_with("td-") {
            c.agent.task_bounds = Some(successrl_deep::config::TaskBounds::PerTask);
        }
        if arm == "td-unit" {
            c.agent.task_range = Some([-1.0, 0.0]);
        }
        let summary = run_tasks(&spec(c, &out, None), false, &mut |_| {}).unwrap();
        assert_eq!(summary.steps, 240);

        // Scores: each task's mean per-step success probability × 100 (Definition 4.3 in
        // the task's own bounds [−W·s, 0]), whatever its scale.
        let tasks = csv_rows(&out.join("tasks.csv"));
        assert_eq!(tasks.len(), 4, "{rule}: two evaluations of two tasks");
        for row in &tasks {
            let scale = if row[1] == "pendulum-r0.01" {
                0.01
            } else {
                100.0
            };
            let per_step = num(&row[2]) / 200.0;
            let by_hand = 100.0 * (per_step + WORST_REWARD * scale) / (WORST_REWARD * scale);
            assert!((num(&row[5]) - by_hand).abs() < 1e-9, "{rule}: {row:?}");
            assert!((0.0..=100.0).contains(&by_hand), "{rule}: {row:?}");
        }
        let metrics = csv_rows(&out.join("metrics.csv"));
        let last = &tasks[2..];
        let mean = (num(&last[0][5]) + num(&last[1][5])) / 2.0;
        assert!(
            (num(&metrics[1][2]) - mean).abs() < 1e-9,
            "eval_return is the mean score"
        );

        // The gradient probe: one row per task and evaluation, shares summing to 1.
        let grads = csv_rows(&out.join("task_gradients.csv"));
        assert_eq!(grads.len(), 4);
        for pair in grads.chunks(2) {
            let total: f64 = pair.iter().map(|r| num(&r[3])).sum();
            assert!((total - 1.0).abs() < 1e-9, "{rule}: {pair:?}");
            assert!(pair.iter().all(|r| num(&r[2]) > 0.0), "{rule}: {pair:?}");
        }
        shares.push(num(&grads[3][3]));

        // Calibration reads every task in its own bounds: the × 0.01 task's targets are
        // its own success probabilities (in the set's bounds they would all be > 0.9999),
        // and so are the predictions, which TD's critic gives in V (Theorem 4.4).
        let loaded = successrl_deep::run::trained::load(&out, &Device::flex()).unwrap();
        let own: Vec<_> = loaded.tasks.iter().map(|t| t.own.unwrap()).collect();
        assert_eq!(own[0].learned, arm != "td", "{arm}");
        assert!((own[0].range.lo + 0.01 * WORST_REWARD).abs() < 1e-12);
        let options = calibration::Options {
            episodes: 1,
            every: 20,
            policy: calibration::RolloutPolicy::Stochastic,
            seed: 0,
            bins: 10,
            max_tail_weight: 1.0,
        };
        let c = calibration::calibrate(&loaded, &options, &mut |_, _| {}).unwrap();
        let small = &c.per_task[0];
        assert!(small.mean_target < 0.99, "{rule}: {}", small.mean_target);
        assert!(c.rows.iter().all(|r| (0.0..=1.0).contains(&r.mc_target)));
        let load = |f: &str| Replay::load(&out.join("checkpoint").join(f)).unwrap();
        replays.push([load("replay.bin"), load("replay.1.bin")]);
    }

    // TD's MSE grows with the scale: on raw rewards the × 100 task takes nearly all of
    // the gradient.
    // Ps⁺'s targets are the same probabilities for both: neither task dominates.
    assert!(shares[0] > 0.99, "TD's × 100 share {}", shares[0]);
    assert!(
        (0.2..0.8).contains(&shares[1]),
        "Ps⁺'s × 100 share {}",
        shares[1]
    );
    // On the per-task map TD's targets are on one scale too: neither task dominates,
    // whatever range they are carried into.
    for share in &shares[2..] {
        assert!(
            (0.2..0.8).contains(share),
            "TD's × 100 share on the per-task map {share}"
        );
    }

    // The random warm-up is the same for every run (same seed, same network shapes), so
    // the stored rewards show the map: Ps⁺ carries the × 0.01 task's rewards into the
    // set's bounds [−100 W, 0] (× 10⁴, which keeps every (R₋ + r)/(R₋ + R₊)); TD stores
    // them raw, and on the per-task map exactly as Ps⁺ does. The × 100 task's bounds are
    // the set's: stored alike.
    let (td, ps, td_mapped) = (&replays[0], &replays[1], &replays[2]);
    for i in 0..100 {
        assert_eq!(td_mapped[0].reward[i], ps[0].reward[i], "{i}");
        assert_eq!(td_mapped[1].reward[i], ps[1].reward[i], "{i}");
    }
    // Into [−1, 0] every task's rewards are divided by its own R₋ (R₊ = 0): each
    // (R₋ + r)/(R₋ + R₊) kept, both tasks on one unit scale.
    let unit = &replays[3];
    for (k, scale) in [(0, 0.01), (1, 100.0)] {
        for i in 0..100 {
            let (raw, mapped) = (td[k].reward[i] as f64, unit[k].reward[i] as f64);
            let want = raw / (scale * WORST_REWARD);
            assert!(
                (mapped - want).abs() < 1e-5,
                "task {k}, {i}: {raw} → {mapped}"
            );
        }
    }
    for i in 0..100 {
        let (raw, mapped) = (td[0].reward[i] as f64, ps[0].reward[i] as f64);
        assert!((-0.01 * WORST_REWARD..=0.0).contains(&raw), "raw {raw}");
        assert!(
            (mapped - 1e4 * raw).abs() <= 1e-5 * mapped.abs().max(1.0),
            "{i}: {raw} {mapped}"
        );
        assert_eq!(td[1].reward[i], ps[1].reward[i]);
    }
}

#[test]
fn a_killed_online_multitask_run_resumes_bit_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, parts) = (tmp.path().join("whole"), tmp.path().join("parts"));
    let c = config("psplus");
    run_tasks(&spec(c.clone(), &whole, None), false, &mut |_| {}).unwrap();
    // Stopped mid-episode (step 170 of a 200-step episode), after one evaluation: the
    // stop checkpoints where it is.
    run_tasks(&spec(c.clone(), &parts, Some(170)), false, &mut |_| {}).unwrap();
    run_tasks(&spec(c, &parts, None), true, &mut |_| {}).unwrap();
    let read = |dir: &Path, f: &str| std::fs::read(dir.join(f)).unwrap();
    for f in [
        "checkpoint/tensors.bin",
        "checkpoint/replay.bin",
        "checkpoint/replay.1.bin",
        "checkpoint/tasks.json",
        "tasks.csv",
        "task_gradients.csv",
    ] {
        assert!(read(&whole, f) == read(&parts, f), "{f} differs");
    }
}

#[test]
fn bad_native_sets_and_batches_are_one_line_errors() {
    for (names, want) in [
        ("pendulum", "at least two"),
        ("pendulum,pendulum-x3", "x3"),
        ("pendulum,pendulum", "twice"),
        ("pendulum,d4rl/hopper", "not a native environment"),
        ("pendulum,,pendulum-r2", "empty"),
    ] {
        let e = TaskSet::parse("native", names).unwrap_err();
        assert!(e.contains(want) && !e.contains('\n'), "{names}: {e}");
    }
    let tmp = tempfile::tempdir().unwrap();
    let mut c = config("td");
    c.agent.batch_size = 33;
    let e = run_tasks(&spec(c, &tmp.path().join("a"), None), false, &mut |_| {}).unwrap_err();
    assert!(e.contains("multiple of 2") && !e.contains('\n'), "{e}");
}
