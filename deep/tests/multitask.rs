//! The multitask protocol of MT80 (Section 5.1, Appendix A.2–A.3) end to end on a small
//! dataset in TD-MPC2's layout (80 task slots, observations and actions zero-padded to 39
//! and 6) that the test writes: one agent over two DeepMind-Control and two Meta-World
//! tasks of different widths, evaluated on the real simulators; the score is TD-MPC2's,
//! recomputed here from the per-task numbers; a killed and resumed run is bit-identical.

mod common;

use common::csv_rows;
use std::path::Path;
use successrl_deep::backend::Device;
use successrl_deep::config::{Config, MatmulPrecision};
use successrl_deep::dataset::synthetic;
use successrl_deep::env::suites;
use successrl_deep::nets::MlpShape;
use successrl_deep::task_set::TaskSet;
use successrl_deep::train::{MultitaskSpec, run_tasks};

const SET: &str = "cartpole-balance,cheetah-run,mw-reach,mw-button-press";

/// Three 30-step episodes per task of `SET` in the MT80 layout (80 slots, 39/6 padding),
/// written by the synthetic-data writer of `successrl data synth`: random within each
/// task's native widths and reward range, zero beyond them.
fn write_dataset(dir: &Path) {
    let tasks: Vec<_> = SET
        .split(',')
        .map(|name| suites::find("mt80", name).unwrap())
        .collect();
    let meta = synthetic::write(dir, &tasks, 80, (39, 6), 12, 30, 0).unwrap();
    assert_eq!((meta.episodes, meta.transitions, meta.tasks), (12, 360, 80));
}

fn config(data: &Path) -> Config {
    let mut c = Config::preset("mt80").unwrap();
    let small = MlpShape::residual(32, 2);
    c.agent.actor = small;
    c.agent.critic = small;
    c.agent.batch_size = 64;
    c.agent.bins = 21;
    c.agent.matmul_precision = MatmulPrecision::F32;
    let t = &mut c.train;
    t.total_steps = 120;
    t.offline_steps = 120;
    t.eval_every = 120;
    t.checkpoint_every = 60;
    t.eval_episodes = 1;
    t.eval_envs = 4;
    t.offline_data = Some(data.display().to_string());
    c
}

fn spec(config: Config, out: &Path, stop_after: Option<usize>) -> MultitaskSpec {
    MultitaskSpec {
        config,
        set: TaskSet::parse("mt80", SET).unwrap(),
        seed: 3,
        out: out.to_path_buf(),
        device: Device::flex(),
        stop_after,
    }
}

#[test]
fn one_agent_trains_on_four_tasks_and_scores_them_like_tdmpc2() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_dataset(&data);
    let mut c = config(&data);
    for rule in ["psplus", "c51"] {
        c.agent.rule = rule.parse().unwrap();
        let out = tmp.path().join(rule);
        let summary = run_tasks(&spec(c.clone(), &out, None), false, &mut |_| {}).unwrap();
        assert_eq!(summary.steps, 120);
        let per_task = csv_rows(&out.join("tasks.csv"));
        assert_eq!(per_task.len(), 4, "{rule}: one row per task");
        // TD-MPC2's score: Meta-World success × 100, DMC return ÷ 10, mean over tasks.
        let mut by_hand = 0.0;
        for row in &per_task {
            let task = suites::find("mt80", &row[1]).unwrap();
            let (ret, success): (f64, f64) = (row[2].parse().unwrap(), row[4].parse().unwrap());
            by_hand += match task.source.as_str() {
                "metaworld" => 100.0 * success,
                _ => {
                    assert!(success.is_nan(), "DMC has no success");
                    ret / 10.0
                }
            };
        }
        by_hand /= 4.0;
        let metrics = csv_rows(&out.join("metrics.csv"));
        assert_eq!(metrics.len(), 1);
        let score: f64 = metrics[0][2].parse().unwrap();
        assert!(
            (score - by_hand).abs() < 1e-9,
            "{rule}: {score} vs {by_hand}"
        );
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
        assert_eq!(run["env"], format!("mt80/{SET}"));
        assert_eq!(run["tasks"].as_array().unwrap().len(), 4);
        // What the run's CPU bytes depend on (the book, "The deep runner": reproducibility).
        let platform = successrl_deep::platform::Platform::this();
        assert_eq!(run["platform"]["simd"], platform.simd.as_str());
        assert_eq!(run["platform"]["libc"], platform.libc.as_str());
    }
}

#[test]
fn a_killed_multitask_run_resumes_bit_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_dataset(&data);
    let mut c = config(&data);
    c.train.task_sampling = "stratified".parse().unwrap();
    let (whole, parts) = (tmp.path().join("whole"), tmp.path().join("parts"));
    run_tasks(&spec(c.clone(), &whole, None), false, &mut |_| {}).unwrap();
    run_tasks(&spec(c.clone(), &parts, Some(60)), false, &mut |_| {}).unwrap();
    assert!(
        !parts.join("metrics.csv").exists(),
        "stopped before its evaluation"
    );
    run_tasks(&spec(c, &parts, None), true, &mut |_| {}).unwrap();
    let tensors = |dir: &Path| std::fs::read(dir.join("checkpoint/tensors.bin")).unwrap();
    assert!(tensors(&whole) == tensors(&parts), "final weights differ");
    assert_eq!(
        std::fs::read_to_string(whole.join("tasks.csv")).unwrap(),
        std::fs::read_to_string(parts.join("tasks.csv")).unwrap()
    );
}

#[test]
fn bad_task_sets_and_data_are_one_line_errors() {
    for (names, want) in [
        ("mw-reach,nope", "nope"),
        ("mw-reach", "at least two"),
        ("mw-reach,,cheetah-run", "empty"),
        ("mw-reach,mw-reach", "twice"),
    ] {
        let e = TaskSet::parse("mt80", names).unwrap_err();
        assert!(e.contains(want) && !e.contains('\n'), "{names}: {e}");
    }
    assert_eq!(TaskSet::parse("mt80", "all").unwrap().tasks.len(), 80);
    let mt30 = TaskSet::parse("mt80", "mt30").unwrap();
    assert_eq!(mt30.tasks.len(), 30);
    assert_eq!(
        (mt30.agent_spec().obs_dim, mt30.agent_spec().action_dim),
        (24, 6)
    );
    assert_eq!(
        TaskSet::parse("mt80", "all").unwrap().agent_spec().obs_dim,
        39
    );

    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_dataset(&data);
    // A task of the set that the data does not hold.
    let mut s = spec(config(&data), &tmp.path().join("a"), None);
    s.set = TaskSet::parse("mt80", "cheetah-run,mw-push").unwrap();
    let e = run_tasks(&s, false, &mut |_| {}).unwrap_err();
    assert!(e.contains("data") && e.contains("no transitions"), "{e}");
    // An online phase takes the same rows from every task's replay.
    let mut c = config(&data);
    c.train.protocol = "online".parse().unwrap();
    c.agent.batch_size = 66;
    let e = run_tasks(&spec(c, &tmp.path().join("b"), None), false, &mut |_| {}).unwrap_err();
    assert!(e.contains("multiple of 4"), "{e}");
}
