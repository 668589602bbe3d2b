//! One loop over a task set: every protocol runs for a multitask set as it does for a
//! single task (RLPD and offline→online included), the measurements after an evaluation
//! (task gradients, calibration over training) are taken offline too, and a set's
//! rewards go through one reward map offline and online (`agent.task_bounds`).

mod common;

use common::csv_rows;
use std::path::Path;
use successrl_deep::backend::Device;
use successrl_deep::config::{Config, Protocol, RuleName, TaskBounds};
use successrl_deep::dataset::{Dataset, synthetic};
use successrl_deep::replay::Segments;
use successrl_deep::run::files;
use successrl_deep::task_set::TaskSet;
use successrl_deep::train::{MultitaskSpec, run_tasks};

/// The same pendulum at rewards × 0.01 and × 100: only the scale differs.
const SET: &str = "pendulum-r0.01,pendulum-r100";

fn set() -> TaskSet {
    TaskSet::parse("native", SET).unwrap()
}

/// Synthetic episodes of both tasks (each task's own widths and reward range).
fn write_data(dir: &Path) {
    synthetic::write(dir, &set().tasks, 2, (3, 1), 8, 50, 0).unwrap();
}

fn config(rule: &str, protocol: &str, data: &Path) -> Config {
    let mut c = Config::preset("pendulum").unwrap();
    c.agent.rule = rule.parse().unwrap();
    c.agent.batch_size = 32;
    c.log.tensorboard = false;
    let t = &mut c.train;
    t.protocol = protocol.parse().unwrap();
    t.offline_data = Some(data.display().to_string());
    t.offline_ratio = 0.5;
    t.offline_steps = 80;
    t.total_steps = 160;
    t.random_steps = 20;
    t.eval_every = 80;
    t.checkpoint_every = 80;
    t.eval_episodes = 1;
    c
}

fn spec(config: Config, out: &Path, stop_after: Option<usize>) -> MultitaskSpec {
    MultitaskSpec {
        config,
        set: set(),
        seed: 7,
        out: out.to_path_buf(),
        device: Device::flex(),
        stop_after,
    }
}

fn phases(out: &Path) -> Vec<String> {
    csv_rows(&out.join(files::METRICS_CSV))
        .into_iter()
        .map(|r| r[1].clone())
        .collect()
}

/// RLPD and offline→online for a multitask set: each phase draws its rows as a single
/// task's does, each task's replay gives an equal share of the online rows, every
/// evaluation scores every task and reads its share of the critic's gradient, and a
/// killed run resumes bit-identically (the tasks' replays and episodes included).
#[test]
fn a_multitask_set_trains_with_rlpd_and_offline_then_online() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_data(&data);
    for (protocol, want) in [
        ("rlpd", ["online", "online"]),
        ("offline-online", ["offline", "online"]),
    ] {
        let c = config("psplus", protocol, &data);
        let whole = tmp.path().join(format!("{protocol}-whole"));
        let summary = run_tasks(&spec(c.clone(), &whole, None), false, &mut |_| {}).unwrap();
        assert_eq!(summary.steps, 160);
        assert_eq!(phases(&whole), want, "{protocol}");
        assert_eq!(csv_rows(&whole.join(files::TASK_METRICS)).len(), 4);
        let shares = csv_rows(&whole.join(files::GRADIENT_METRICS));
        assert_eq!(
            shares.len(),
            4,
            "{protocol}: a share per task and evaluation"
        );
        for pair in shares.chunks(2) {
            let s: f64 = pair.iter().map(|r| r[3].parse::<f64>().unwrap()).sum();
            assert!(
                (s - 1.0).abs() < 1e-9,
                "{protocol}: shares sum to 1: {pair:?}"
            );
        }
        let ckpt = whole.join("checkpoint");
        for f in [files::EPISODES, "replay.bin", "replay.1.bin"] {
            assert!(ckpt.join(f).exists(), "{protocol}: {f}");
        }
        let parts = tmp.path().join(format!("{protocol}-parts"));
        run_tasks(&spec(c.clone(), &parts, Some(100)), false, &mut |_| {}).unwrap();
        run_tasks(&spec(c, &parts, None), true, &mut |_| {}).unwrap();
        for f in ["tensors.bin", "replay.bin", "replay.1.bin", files::EPISODES] {
            assert!(
                std::fs::read(ckpt.join(f)).unwrap()
                    == std::fs::read(parts.join("checkpoint").join(f)).unwrap(),
                "{protocol}: {f} differs after kill and resume"
            );
        }
        let rows = |d: &Path| {
            csv_rows(&d.join(files::METRICS_CSV))
                .into_iter()
                .map(|mut r| {
                    r.pop(); // wall_seconds
                    r
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(rows(&whole), rows(&parts), "{protocol}: metrics");
    }
}

/// An offline multitask run measures what an online one does after each evaluation: the
/// critic's gradient on each task's own rows, and its calibration on rollouts of every
/// task; and it writes no replay (it has none).
#[test]
fn an_offline_multitask_run_reads_task_gradients_and_calibration() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_data(&data);
    let mut c = config("td", "offline", &data);
    c.train.calibration_episodes = 1;
    let out = tmp.path().join("run");
    run_tasks(&spec(c, &out, None), false, &mut |_| {}).unwrap();
    assert_eq!(phases(&out), ["offline", "offline"]);
    let shares = csv_rows(&out.join(files::GRADIENT_METRICS));
    assert_eq!(shares.len(), 4);
    assert!(
        shares.iter().all(|r| r[2].parse::<f64>().unwrap() > 0.0),
        "{shares:?}"
    );
    let calibration = csv_rows(&out.join(files::CALIBRATION));
    let tasks: Vec<&str> = calibration.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(
        tasks,
        [
            "all",
            "pendulum-r0.01",
            "pendulum-r100",
            "all",
            "pendulum-r0.01",
            "pendulum-r100"
        ]
    );
    let ckpt = out.join("checkpoint");
    assert!(!ckpt.join("replay.bin").exists() && !ckpt.join(files::EPISODES).exists());
    // The run records where it posed its tasks.
    let text = std::fs::read_to_string(out.join(files::CONFIG)).unwrap();
    let recorded = Config::parse(&text, "config.toml").unwrap();
    assert_eq!(recorded.agent.task_bounds, Some(TaskBounds::Union));
}

/// Offline and online rewards take one map, the same for every rule: with per-task
/// bounds the data serves each task's rewards carried into the set's range exactly as the
/// online loop stores them; under union bounds they are served as recorded. Absent, the
/// bounds are the paper's agents': union offline, online per-task for Ps⁺ and union for
/// TD.
#[test]
fn offline_rewards_take_the_same_per_task_map_as_online_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_data(&data);
    let set = set();
    let spec = set.agent_spec();
    let small = set.reward_map(TaskBounds::PerTask, spec.reward_range, 0);
    assert_eq!(small, Some((set.tasks[0].reward, spec.reward_range)));
    assert_eq!(
        set.reward_map(TaskBounds::PerTask, spec.reward_range, 1),
        None,
        "its own range is the set's"
    );
    assert_eq!(
        set.reward_map(TaskBounds::Union, spec.reward_range, 0),
        None
    );
    // Absent, one policy offline and online: per-task for Ps⁺, the union for the others;
    // a stored config written before runs recorded the key keeps the union offline.
    for protocol in [Protocol::Offline, Protocol::Online, Protocol::Rlpd] {
        assert_eq!(TaskSet::bounds(None, RuleName::PsPlus), TaskBounds::PerTask);
        assert_eq!(
            TaskSet::bounds(None, RuleName::PsPlusBeta),
            TaskBounds::PerTask
        );
        assert_eq!(TaskSet::bounds(None, RuleName::Td), TaskBounds::Union);
        assert_eq!(TaskSet::bounds(None, RuleName::HlGauss), TaskBounds::Union);
        let stored = TaskSet::stored_bounds(None, protocol, RuleName::PsPlus);
        let legacy = match protocol {
            Protocol::Offline => TaskBounds::Union,
            _ => TaskBounds::PerTask,
        };
        assert_eq!(stored, legacy, "{protocol:?}");
    }
    let chosen = TaskSet::bounds(Some(TaskBounds::PerTask), RuleName::Td);
    assert_eq!(chosen, TaskBounds::PerTask);
    // agent.task_range replaces the range the tasks are carried into, per-task only.
    let mut agent = config("td", "offline", &data).agent;
    agent.task_range = Some([-1.0, 0.0]);
    let unit = set
        .posed_spec(&agent, TaskBounds::PerTask)
        .unwrap()
        .reward_range;
    assert_eq!((unit.lo, unit.hi), (-1.0, 0.0));
    assert_eq!(
        set.reward_map(TaskBounds::PerTask, unit, 1),
        Some((set.tasks[1].reward, unit)),
        "mapped even where the task's range is the union"
    );
    let e = set.posed_spec(&agent, TaskBounds::Union).unwrap_err();
    assert!(e.contains("per-task"), "{e}");
    let single = TaskSet::single("pendulum", &Default::default()).unwrap();
    let e = single.posed_spec(&agent, TaskBounds::PerTask).unwrap_err();
    assert!(e.contains("single-task"), "{e}");

    let raw = set.select(Dataset::open(&data).unwrap()).unwrap();
    let mut mapped = set.select(Dataset::open(&data).unwrap()).unwrap();
    mapped.map_rewards(vec![small, None]);
    let (own, shared) = small.unwrap();
    let mut seen = [0, 0];
    for j in 0..raw.starts() {
        let i = raw.start(j);
        let task = raw.task(i) as usize;
        seen[task] += 1;
        let want = match task {
            0 => own.map_into(&shared, f64::from(raw.reward(i))),
            _ => f64::from(raw.reward(i)),
        };
        // The online loop maps the f64 reward and stores it as f32; offline rewards are
        // stored as f64 and served the same way.
        let stored = mapped.reward(i);
        assert!(
            (f64::from(stored) - want).abs() <= 1e-6 * want.abs().max(1.0),
            "task {task} at {i}: {stored} vs {want}"
        );
    }
    assert!(seen[0] > 0 && seen[1] > 0);
}
