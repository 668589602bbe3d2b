//! `successrl calibrate RUN` end to end: on short Pendulum runs (a Ps⁺ critic, whose
//! predictions are probabilities, and a TD critic, whose Theorem 4.4 image may leave
//! `[0, 1]`), an own environment that both terminates and truncates, a simulator task
//! through the bridge and a two-task MT80 run, the rows, summary and reliability diagram
//! are written and agree with each other; a seed repeats a calibration; bad input is one
//! `error:` line with exit status 2 that writes nothing.

mod common;
use common::{SMALL, stderr, stdout, successrl};
use serde_json::Value;
use std::path::Path;

/// A `rule` run of `steps` steps in `dir/name` (`extra`: more train flags).
fn train(dir: &Path, name: &str, rule: &str, steps: &str, extra: &[&str]) {
    let o = common::train_small(dir, name, rule, steps, extra);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn calibrate(run: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["calibrate", run.to_str().unwrap()];
    args.extend_from_slice(extra);
    successrl(&args)
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// `calibration.csv` as (task, episode, t, prediction, mc_target, tail_weight).
fn rows(dir: &Path) -> Vec<(String, usize, usize, f64, f64, f64)> {
    let text = std::fs::read_to_string(dir.join("calibration.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("task,episode,t,prediction,mc_target,tail_weight,terminated")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().unwrap();
            (
                f[0].to_string(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
                num(3),
                num(4),
                num(5),
            )
        })
        .collect()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` is not a number: {v}"))
}

/// What every summary must satisfy: finite numbers, probabilities (targets, ECE, shares)
/// in `[0, 1]`, bins that hold every row, a bias inside its interval, and the rows of the
/// CSV (of `task`, or all) behind it. A multitask run's tasks are read in their own
/// bounds, where a critic trained in the set's (union) construction can predict beyond
/// `[0, 1]` (Theorem 4.4 carries its `V` there) and its truncated targets' tails with it:
/// there (`!unit_targets`) targets and ECE are only finite.
fn check_summary(
    s: &Value,
    csv: &[(String, usize, usize, f64, f64, f64)],
    task: Option<&str>,
    unit_targets: bool,
) {
    let mine: Vec<_> = csv
        .iter()
        .filter(|r| task.is_none_or(|t| r.0 == t))
        .collect();
    assert_eq!(num(s, "rows") as usize, mine.len());
    for key in ["mean_target", "ece", "outside_unit", "mean_tail_weight"] {
        let v = num(s, key);
        let unit = unit_targets || !matches!(key, "mean_target" | "ece");
        assert!(
            v.is_finite() && (!unit || (0.0..=1.0).contains(&v)),
            "{key} = {v}"
        );
    }
    for key in ["bias", "rmse", "mean_prediction", "mean_return"] {
        assert!(num(s, key).is_finite(), "{key}");
    }
    // The whole bias: the rows' gaps over the share of their targets that is not the
    // critic's own tail; the plain mean is what the rows show.
    let bias = num(s, "bias");
    let gaps = mine.iter().map(|r| r.3 - r.4).sum::<f64>();
    let pooled = gaps / mine.iter().map(|r| 1.0 - r.5).sum::<f64>();
    assert!(
        (bias - pooled).abs() < 1e-9,
        "bias {bias} vs the CSV's {pooled}"
    );
    let shown = gaps / mine.len() as f64;
    assert!((num(s, "raw_bias") - shown).abs() < 1e-9);
    let ci = s["bias_ci"].as_array().expect("an interval");
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(
        lo <= bias && bias <= hi && lo < hi,
        "{bias} outside [{lo}, {hi}]"
    );
    let outside =
        mine.iter().filter(|r| !(0.0..=1.0).contains(&r.3)).count() as f64 / mine.len() as f64;
    assert!((num(s, "outside_unit") - outside).abs() < 1e-12);
    let bins = s["bins"].as_array().unwrap();
    let counted: u64 = bins.iter().map(|b| b["count"].as_u64().unwrap()).sum();
    assert_eq!(counted as usize, mine.len(), "bins hold every row");
    for b in bins.iter().filter(|b| b["count"].as_u64().unwrap() > 0) {
        let t = num(b, "mean_target");
        assert!(
            t.is_finite() && (!unit_targets || (0.0..=1.0).contains(&t)),
            "{b}"
        );
    }
    for r in &mine {
        assert!(
            r.4.is_finite() && (!unit_targets || (0.0..=1.0).contains(&r.4)),
            "MC target {r:?}"
        );
        assert!(r.3.is_finite() && (0.0..=1.0).contains(&r.5), "{r:?}");
    }
}

/// A Ps⁺ run: every file, predictions in `[0, 1]`, a row every 4th step with the tail
/// weight `γ^{200−t}` of a truncated 200-step episode; the same seed writes the same rows,
/// another seed others; the deterministic actor is an option.
#[test]
fn a_psplus_run_is_calibrated_in_success_units_and_a_seed_repeats_it() {
    let dir = tempfile::tempdir().unwrap();
    train(dir.path(), "run", "psplus", "200", &[]);
    let run = dir.path().join("run");
    let flags = [
        "--episodes",
        "3",
        "--every",
        "4",
        "--bins",
        "5",
        "--seed",
        "1",
    ];
    let o = calibrate(&run, &flags);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = run.join("calibration");
    for f in [
        "calibration.csv",
        "summary.json",
        "reliability.png",
        "reliability.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let text = stdout(&o);
    assert!(
        text.contains("psplus critic of pendulum at step 200") && text.contains("ECE"),
        "{text}"
    );
    let s = summary(&out);
    let csv = rows(&out);
    assert_eq!(csv.len(), 3 * 50);
    assert_eq!(
        (s["rule"].as_str(), s["policy"].as_str()),
        (Some("psplus"), Some("stochastic"))
    );
    let overall = &s["overall"];
    check_summary(overall, &csv, None, true);
    assert_eq!(overall["bins"].as_array().unwrap().len(), 5);
    assert_eq!(
        num(overall, "outside_unit"),
        0.0,
        "a Ps⁺ critic predicts probabilities"
    );
    assert!(csv.iter().all(|r| (0.0..=1.0).contains(&r.3)));
    assert_eq!(s["tasks"].as_array().unwrap().len(), 1);
    let gamma = num(&s, "gamma");
    for r in &csv {
        assert_eq!(r.2 % 4, 0);
        assert!((r.5 - gamma.powi(200 - r.2 as i32)).abs() < 1e-9, "{r:?}");
    }

    let again = dir.path().join("again");
    let o = calibrate(
        &run,
        &[&flags[..], &["--out", again.to_str().unwrap()]].concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let same = |a: &Path, b: &Path| {
        ["calibration.csv", "summary.json"]
            .iter()
            .all(|f| std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap())
    };
    assert!(same(&out, &again), "the same seed, other rows");
    let other = dir.path().join("other");
    let o = calibrate(
        &run,
        &[
            &flags[..6],
            &["--seed", "2", "--out", other.to_str().unwrap()],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!same(&other, &again), "another seed, the same rows");

    let o = calibrate(&run, &["--episodes", "2", "--policy", "deterministic"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["policy"].as_str(), Some("deterministic"));
    check_summary(&s["overall"], &rows(&out), None, true);
}

/// A TD critic's value mapped by Theorem 4.4 may leave `[0, 1]`: it is kept as is and the
/// share outside is reported (the bins still hold every row).
#[test]
fn a_td_run_is_mapped_to_success_units_and_the_share_outside_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    train(dir.path(), "run", "td", "200", &[]);
    let run = dir.path().join("run");
    let o = calibrate(&run, &["--episodes", "2", "--every", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = run.join("calibration");
    let s = summary(&out);
    assert_eq!(s["rule"].as_str(), Some("td"));
    let csv = rows(&out);
    assert_eq!(csv.len(), 2 * 40);
    check_summary(&s["overall"], &csv, None, true);
    assert!(stdout(&o).contains("outside [0, 1]"), "{}", stdout(&o));
}

/// A simulator task through the bridge (which cannot snapshot a state: the estimator
/// needs none).
#[test]
fn a_suite_task_is_calibrated_through_the_bridge() {
    let dir = tempfile::tempdir().unwrap();
    let task = [
        "--suite",
        "mt80",
        "--task",
        "pendulum-swingup",
        "train.random_steps=10",
        "train.eval_every=10",
        "train.checkpoint_every=10",
    ];
    train(dir.path(), "run", "psplus", "10", &task);
    let run = dir.path().join("run");
    let o = calibrate(&run, &["--episodes", "2", "--every", "25"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = run.join("calibration");
    let s = summary(&out);
    assert_eq!(s["env"].as_str(), Some("mt80/pendulum-swingup"));
    let csv = rows(&out);
    // 500-step episodes, rows at t = 0, 25, …, 475.
    assert_eq!(csv.len(), 2 * 20);
    check_summary(&s["overall"], &csv, None, true);
}

/// Reward −½ in `[−1, 0]` at every step; every other episode terminates after 5 steps,
/// the others run into the 8-step time limit.
const ENDS_ENV: &str = r#"
import gymnasium as gym
import numpy as np


class Ends(gym.Env):
    """Reward −½ at every step; every other episode terminates after 5 steps, the others
    run into the 8-step time limit."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.resets = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self.t = 0
        self.x = float(self.np_random.uniform(-1, 1))
        return np.array([self.x, 0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        self.x += 0.1 * float(action[0])
        ends = self.resets % 2 == 0 and self.t == 5
        return np.array([self.x, self.t / 8], np.float32), -0.5, ends, False, {}


gym.register("Ends-v0", entry_point=Ends, max_episode_steps=8)
"#;

/// An own environment (`gymnasium:ID` with its module and range from run.json), whose
/// constant reward makes every target exact: `p(−½) = ½` and a terminal state's
/// `R₋/(R₋+R₊) = 1` give `G_t = ½(1 − γ^{5−t}) + γ^{5−t}` after a termination; after the
/// time limit `G_t = ½(1 − w) + w·tail` with `w = γ^{8−t}`, one tail per episode.
#[test]
fn an_own_environment_gets_the_terminal_and_the_truncated_tails() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("ends_env.py"), ENDS_ENV).unwrap();
    std::fs::write(dir.path().join("small.toml"), SMALL).unwrap();
    let run_in = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
            .args(args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    };
    run_in(&[
        "train",
        "--rule",
        "td",
        "--env",
        "gymnasium:Ends-v0",
        "--env-module",
        "ends_env",
        "--reward-range=-1,0",
        "--steps",
        "40",
        "--config",
        "small.toml",
        "--out",
        "run",
        "train.random_steps=20",
        "train.eval_every=40",
        "train.checkpoint_every=40",
    ]);
    run_in(&["calibrate", "run", "--episodes", "4"]);
    let out = dir.path().join("run/calibration");
    let s = summary(&out);
    let gamma = num(&s, "gamma");
    assert_eq!(num(&s["overall"], "terminated_episodes"), 2.0);
    let text = std::fs::read_to_string(out.join("calibration.csv")).unwrap();
    let mut tails: Vec<Vec<f64>> = vec![Vec::new(); 4];
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (e, t): (usize, i32) = (f[1].parse().unwrap(), f[2].parse().unwrap());
        let (g, w): (f64, f64) = (f[4].parse().unwrap(), f[5].parse().unwrap());
        if f[6] == "1" {
            let d = gamma.powi(5 - t);
            assert!((g - (0.5 * (1.0 - d) + d)).abs() < 1e-12, "{line}");
            assert_eq!(w, 0.0, "{line}");
        } else {
            assert!((w - gamma.powi(8 - t)).abs() < 1e-12, "{line}");
            tails[e].push((g - 0.5 * (1.0 - w)) / w);
        }
    }
    let truncated: Vec<&Vec<f64>> = tails.iter().filter(|t| !t.is_empty()).collect();
    assert_eq!(truncated.len(), 2);
    for t in truncated {
        assert_eq!(t.len(), 8);
        assert!(
            t.iter().all(|x| (x - t[0]).abs() < 1e-9),
            "one tail per episode: {t:?}"
        );
    }
    check_summary(&s["overall"], &rows(&out), None, true);
}

/// A two-task MT80 run (offline on synthetic data): one environment per task, a summary
/// per task and overall, the task column naming each row's task.
#[test]
fn a_multitask_run_is_calibrated_per_task_and_overall() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let tasks = "cartpole-balance,mw-reach";
    let o = successrl(&[
        "data",
        "synth",
        "--tasks",
        tasks,
        "--transitions",
        "400",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let flags = [
        "--suite",
        "mt80",
        "--tasks",
        tasks,
        "--offline-data",
        data.to_str().unwrap(),
        "train.protocol=offline",
        "train.eval_every=20",
        "train.checkpoint_every=20",
        "agent.batch_size=16",
    ];
    train(dir.path(), "mt", "psplus", "20", &flags);
    let run = dir.path().join("mt");
    let o = calibrate(&run, &["--episodes", "2", "--every", "10"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = run.join("calibration");
    let s = summary(&out);
    let csv = rows(&out);
    check_summary(&s["overall"], &csv, None, false);
    let per_task = s["tasks"].as_array().unwrap();
    let names: Vec<&str> = per_task
        .iter()
        .map(|t| t["task"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["mt80/cartpole-balance", "mt80/mw-reach"]);
    let mut total = 0;
    for (t, name) in per_task.iter().zip(&names) {
        check_summary(t, &csv, Some(name), false);
        assert_eq!(num(t, "episodes"), 2.0);
        total += num(t, "rows") as usize;
    }
    assert_eq!(total, csv.len());
    assert!(stdout(&o).contains("mt80/mw-reach"), "{}", stdout(&o));
}

/// Bad input is one line with exit status 2, and a refused calibration writes nothing.
#[test]
fn bad_input_is_one_error_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let file = dir.path().join("file.txt");
    std::fs::write(&file, "not a run").unwrap();
    let cases: [(&Path, &[&str], &str); 6] = [
        (&empty, &[], "no checkpoint"),
        (&file, &[], "not a run directory"),
        (&empty, &["--episodes", "0"], "--episodes"),
        (&empty, &["--bins", "0"], "--bins"),
        (&empty, &["--every", "0"], "--every"),
        (&empty, &["--backend", "nope"], "--backend"),
    ];
    for (run, flags, want) in cases {
        let o = calibrate(run, flags);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{flags:?}: {e}");
        assert!(
            e.starts_with("error: ") && e.lines().count() == 1,
            "{flags:?}: {e}"
        );
        assert!(e.contains(want), "{flags:?}: `{want}` missing from {e}");
    }
    assert_eq!(
        std::fs::read_dir(&empty).unwrap().count(),
        0,
        "nothing written"
    );
}

/// `--out RUN` (or a folder or file inside it) is refused before anything is written: the
/// run's training-time calibration.csv and every other file stay as they were, and the
/// run still resumes. The default RUN/calibration, made for this command, still works.
#[test]
fn an_out_inside_the_run_is_refused_and_the_run_still_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    // Its own calibration.csv over training: what `--out RUN` would overwrite.
    let measured = ["train.calibration_episodes=1"];
    train(tmp.path(), "run", "psplus", "200", &measured);
    let run = tmp.path().join("run");
    let snapshot = |dir: &Path| {
        let mut files = Vec::new();
        let mut todo = vec![dir.to_path_buf()];
        while let Some(d) = todo.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                match p.is_dir() {
                    true => todo.push(p),
                    false => files.push((p.clone(), std::fs::read(&p).unwrap())),
                }
            }
        }
        files.sort();
        files
    };
    let before = snapshot(&run);
    assert!(before.iter().any(|(p, _)| p.ends_with("calibration.csv")));
    let inside = [
        run.clone(),
        run.join("checkpoint"),
        run.join("calibration.csv"),
        run.join("calibration/../figures"),
    ];
    for out in &inside {
        let o = calibrate(&run, &["--episodes", "1", "--out", out.to_str().unwrap()]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        assert!(
            e.starts_with("error: --out ") && e.contains("lies in the run directory"),
            "{e}"
        );
    }
    assert!(before == snapshot(&run), "a refused --out changed the run");
    let o = common::train_small(
        tmp.path(),
        "run",
        "psplus",
        "300",
        &["--resume", measured[0]],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = calibrate(&run, &["--episodes", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(run.join("calibration/summary.json").is_file());
}
