//! `successrl report` end to end on real (short) Pendulum runs: tables in the paper's
//! layout in three formats, every figure, the published tables beside ours, and clear
//! errors for a directory without runs, an unfinished run and runs of different lengths.

mod common;
use common::successrl;
use std::path::Path;
use std::process::Output;

const SMALL: &str = "[agent]\nbatch_size = 16\nactor = { width = 16, depth = 3 }\n\
critic = { width = 16, depth = 3 }\n[train]\nrandom_steps = 50\neval_every = 100\n\
eval_episodes = 1\ncheckpoint_every = 100\n";

fn train(dir: &Path, rule: &str, seed: &str, steps: &str, extra: &str) {
    let config = dir.join(format!("{rule}{seed}.toml"));
    let text = SMALL.replacen("[agent]\n", &format!("[agent]\n{extra}"), 1);
    std::fs::write(&config, text).unwrap();
    let out = dir.join(format!("runs/pendulum/{rule}{}/seed{seed}", extra.len()));
    let o = successrl(&[
        "train",
        "--rule",
        rule,
        "--seed",
        seed,
        "--steps",
        steps,
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn report(dir: &Path) -> Output {
    let runs = dir.join("runs");
    let out = dir.join("report");
    successrl(&[
        "report",
        runs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resamples",
        "2000",
    ])
}

#[test]
fn a_report_from_runs_has_every_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    for seed in ["0", "1"] {
        train(dir.path(), "td", seed, "200", "");
        train(dir.path(), "psplus", seed, "200", "");
        train(dir.path(), "psplus-beta", seed, "200", "nu_floor = 4.0\n");
    }
    let o = report(dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("report");
    for f in [
        "table-pendulum.md",
        "table-pendulum.csv",
        "table-pendulum.tex",
        "README.md",
        "figure2.png",
        "figure2.svg",
        "figure2-paper.png",
        "figure3-pendulum.png",
        "figure4.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let md = std::fs::read_to_string(out.join("table-pendulum.md")).unwrap();
    assert!(md.contains("| | TD | Ps⁺ | Ps⁺ β-KL (ν=4) |"), "{md}");
    assert!(
        md.contains("| **Total** |") && md.contains("2 seed(s) per task"),
        "{md}"
    );
    // The best agent of the single task scores 100 on some seed, so one cell is bold.
    assert!(md.matches("**").count() >= 4, "{md}");
    let csv = std::fs::read_to_string(out.join("table-pendulum.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * 3, "{csv}");
    let index = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(
        index.contains("Paper, Table 4") && index.contains("![Figure 4"),
        "{index}"
    );
}

#[test]
fn bad_run_directories_are_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("runs")).unwrap();
    let o = report(dir.path());
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no runs found"));

    train(dir.path(), "td", "0", "200", "");
    train(dir.path(), "td", "1", "300", "");
    let o = report(dir.path());
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("ran 200 steps but") && e.contains("ran 300"),
        "{e}"
    );

    // A run stopped before its end (its config asks for more steps than it logged).
    let dir = tempfile::tempdir().unwrap();
    train(dir.path(), "td", "0", "200", "");
    let config = dir.path().join("runs/pendulum/td0/seed0/config.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(
        &config,
        text.replace("total_steps = 200", "total_steps = 400"),
    )
    .unwrap();
    let o = report(dir.path());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("unfinished run (last evaluation at step 200 of 400)"),
        "{e}"
    );
}

/// A D4RL run directory as `train` leaves it, written by hand: the report reads only
/// `run.json`, `config.toml` and `metrics.csv`, so a final return can be chosen.
fn d4rl_run(dir: &Path, task: &str, rule: &str, seed: u64, ret: f64, data: &Path) {
    let out = dir.join(format!("runs/d4rl/{task}/{rule}/seed{seed}"));
    std::fs::create_dir_all(&out).unwrap();
    let run = format!("{{\"env\":\"d4rl/{task}\",\"seed\":{seed}}}\n");
    std::fs::write(out.join("run.json"), run).unwrap();
    let preset = include_str!("../configs/deep/d4rl.toml")
        .replace("rule = \"psplus\"", &format!("rule = \"{rule}\""))
        .replace("total_steps = 2_000_000", "total_steps = 100")
        .replace("matmul_precision = \"auto\"", "matmul_precision = \"f32\"")
        .replace(
            "offline_data = \"data/{suite}/{task}\"",
            &format!("offline_data = {:?}", data.display().to_string()),
        );
    std::fs::write(out.join("config.toml"), preset).unwrap();
    let metrics =
        format!("step,phase,eval_return,eval_success\n50,online,0,0\n100,online,{ret},0\n");
    std::fs::write(out.join("metrics.csv"), metrics).unwrap();
}

/// The D4RL-normalised table: 100·(R − ref_min)/(ref_max − ref_min) with the registry's
/// references (pen: D4RL's infos.py), and a dataset's own metadata winning over them
/// (hammer here, with made-up references that the registry does not have).
#[test]
fn d4rl_scores_use_the_datasets_reference_returns_over_the_registry() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data/hammer");
    std::fs::create_dir_all(&data).unwrap();
    let meta = serde_json::json!({
        "format": "successrl-dataset-1", "obs_dim": 46, "action_dim": 26, "episodes": 1,
        "transitions": 1, "tasks": 1, "clipped_actions": 0, "task": "d4rl/hammer",
        "source": { "format": "minari", "path": "x", "dataset_id": "D4RL/hammer/expert-v2",
                    "ref_min_score": 0.0, "ref_max_score": 1000.0, "relabelled_for": null }
    });
    std::fs::write(data.join("meta.json"), meta.to_string()).unwrap();
    let none = dir.path().join("data/none");
    for (seed, (td, ps)) in [(1000.0, 2000.0), (1500.0, 2500.0)].into_iter().enumerate() {
        d4rl_run(dir.path(), "pen", "td", seed as u64, td, &none);
        d4rl_run(dir.path(), "pen", "psplus", seed as u64, ps, &none);
        d4rl_run(dir.path(), "hammer", "td", seed as u64, td / 10.0, &data);
        d4rl_run(
            dir.path(),
            "hammer",
            "psplus",
            seed as u64,
            ps / 10.0,
            &data,
        );
    }
    let o = report(dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.path().join("report/table-d4rl-d4rl-score.csv")).unwrap();
    let cell = |row: &str, agent: &str| -> f64 {
        let line = csv
            .lines()
            .find(|l| l.starts_with(&format!("{row},{agent},")))
            .unwrap_or_else(|| panic!("{row} {agent}: {csv}"));
        line.split(',').nth(2).unwrap().parse().unwrap()
    };
    // D4RL infos.py: pen 96.262799 / 3076.8331017826877.
    let pen = |r: f64| 100.0 * (r - 96.262799) / (3076.8331017826877 - 96.262799);
    assert!(
        (cell("pen", "TD") - (pen(1000.0) + pen(1500.0)) / 2.0).abs() < 1e-9,
        "{csv}"
    );
    assert!(
        (cell("pen", "Ps⁺") - (pen(2000.0) + pen(2500.0)) / 2.0).abs() < 1e-9,
        "{csv}"
    );
    // Hammer: the dataset's [0, 1000], not the registry's D4RL [−274.9, 12794.1].
    assert!((cell("hammer", "TD") - 12.5).abs() < 1e-9, "{csv}");
    assert!((cell("hammer", "Ps⁺") - 22.5).abs() < 1e-9, "{csv}");
    let index = std::fs::read_to_string(dir.path().join("report/README.md")).unwrap();
    assert!(index.contains("D4RL-normalised score"), "{index}");
}

/// Multitask MT80 runs (hand-written as `train --tasks` leaves them): Table 6's cell is the
/// set's TD-MPC2 score from `metrics.csv`, the per-task table reads `tasks.csv`'s last
/// evaluation, and the paper's Table 6 sits beside them.
#[test]
fn mt80_multitask_runs_give_table_6_and_a_per_task_table() {
    let dir = tempfile::tempdir().unwrap();
    for (rule, score, reach) in [("td", 40.0, 20.0), ("psplus", 60.0, 90.0)] {
        let out = dir.path().join(format!("runs/mt80/all/{rule}/seed0"));
        std::fs::create_dir_all(&out).unwrap();
        let run = "{\"env\":\"mt80/mw-reach,cheetah-run\",\"seed\":0,\"tasks\":[\"mw-reach\",\"cheetah-run\"]}";
        std::fs::write(out.join("run.json"), run).unwrap();
        let preset = include_str!("../configs/deep/mt80.toml")
            .replace("rule = \"psplus\"", &format!("rule = \"{rule}\""))
            .replace("total_steps = 3_800_000", "total_steps = 100")
            .replace("matmul_precision = \"auto\"", "matmul_precision = \"f32\"");
        std::fs::write(out.join("config.toml"), preset).unwrap();
        let metrics = format!(
            "step,phase,eval_return,eval_success\n50,offline,1,0\n100,offline,{score},0.5\n"
        );
        std::fs::write(out.join("metrics.csv"), metrics).unwrap();
        let tasks = format!(
            "step,task,eval_return,eval_return_std,eval_success,score\n\
             50,mw-reach,1,0,0,0\n50,cheetah-run,10,0,NaN,1\n\
             100,mw-reach,5,0,{},{reach}\n100,cheetah-run,{},0,NaN,{}\n",
            reach / 100.0,
            10.0 * (2.0 * score - reach),
            2.0 * score - reach
        );
        std::fs::write(out.join("tasks.csv"), tasks).unwrap();
    }
    let o = report(dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.path().join("report/table-mt80.csv")).unwrap();
    assert!(csv.contains("Normalized score,TD,40,"), "{csv}");
    assert!(csv.contains("Normalized score,Ps⁺,60,"), "{csv}");
    let per_task = std::fs::read_to_string(dir.path().join("report/table-mt80-tasks.csv")).unwrap();
    assert!(per_task.contains("mw-reach,Ps⁺,90,"), "{per_task}");
    assert!(per_task.contains("cheetah-run,TD,60,"), "{per_task}");
    assert!(
        per_task.contains("Normalized score,Ps⁺,60,"),
        "the mean over tasks: {per_task}"
    );
    let index = std::fs::read_to_string(dir.path().join("report/README.md")).unwrap();
    assert!(index.contains("Paper, Table 6"), "{index}");
    assert!(dir.path().join("report/figure3-mt80.png").is_file());
}

/// Runs outside a sweep that differ in a hyper-parameter other than rule, bins and ν
/// (here only the learning rate) are two columns named by it, never one.
#[test]
fn runs_differing_in_any_config_key_are_separate_columns() {
    let dir = tempfile::tempdir().unwrap();
    for seed in 0..2 {
        let run = |name: &str| dir.path().join(format!("runs/pendulum/{name}/seed{seed}"));
        common::synthetic_run(&run("td-a"), "td", "3e-4", seed, &[-900.0, -200.0]);
        common::synthetic_run(&run("td-b"), "td", "1e-3", seed, &[-900.0, -600.0]);
        common::synthetic_run(&run("psplus"), "psplus", "3e-4", seed, &[-900.0, -300.0]);
    }
    let o = report(dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.path().join("report/table-pendulum.md")).unwrap();
    assert!(
        md.contains("| | TD (learning_rate=0.0003) | TD (learning_rate=0.001) | Ps⁺ |"),
        "{md}"
    );
    assert!(md.contains("2 seed(s) per task"), "{md}");
    // TD at 3e-4 ends at −200 on both seeds, the best run: 100 on the task.
    let csv = std::fs::read_to_string(dir.path().join("report/table-pendulum.csv")).unwrap();
    assert!(
        csv.lines()
            .any(|l| l.starts_with("pendulum,TD (learning_rate=0.0003),100")),
        "{csv}"
    );
}

/// The pendulum's variants are rows of one table (its floor from each variant's own
/// bounds), and runs that `successrl calibrate` has read add the critics' bias and ECE
/// tables, in success-probability points, without bold (higher is not better there).
#[test]
fn pendulum_variants_are_rows_and_calibrated_runs_get_bias_tables() {
    let dir = tempfile::tempdir().unwrap();
    for (env, scale) in [("pendulum", 1.0), ("pendulum-r100", 100.0)] {
        for seed in 0..2 {
            for (rule, bias) in [("td", 0.25), ("psplus", -0.125)] {
                let run = dir.path().join(format!("runs/{env}/{rule}/seed{seed}"));
                let returns = [-900.0 * scale, (-300.0 - 100.0 * seed as f64) * scale];
                common::synthetic_run(&run, rule, "3e-4", seed, &returns);
                let json = format!("{{\"env\":\"{env}\",\"seed\":{seed}}}\n");
                std::fs::write(run.join("run.json"), json).unwrap();
                std::fs::create_dir_all(run.join("calibration")).unwrap();
                let summary = format!("{{\"overall\": {{\"bias\": {bias}, \"ece\": 0.0625}}}}");
                std::fs::write(run.join("calibration/summary.json"), summary).unwrap();
            }
        }
    }
    let o = report(dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.path().join("report/table-pendulum.csv")).unwrap();
    // Both variants are rows; the same returns ÷ scale normalise to the same scores.
    let score = |task: &str, agent: &str| -> f64 {
        let line = csv
            .lines()
            .find(|l| l.starts_with(&format!("{task},{agent},")))
            .unwrap_or_else(|| panic!("{task} {agent}: {csv}"));
        line.split(',').nth(2).unwrap().parse().unwrap()
    };
    for agent in ["TD", "Ps⁺"] {
        assert!((score("pendulum", agent) - score("pendulum-r100", agent)).abs() < 1e-9);
    }
    let bias = std::fs::read_to_string(
        dir.path()
            .join("report/table-pendulum-calibration-bias.csv"),
    )
    .unwrap();
    // × 100: TD's 0.25 and Ps⁺'s −0.125 at both scales, as the summaries say.
    let cell = |task: &str, agent: &str| -> (f64, String) {
        let line = bias
            .lines()
            .find(|l| l.starts_with(&format!("{task},{agent},")))
            .unwrap_or_else(|| panic!("{task} {agent}: {bias}"));
        let f: Vec<&str> = line.split(',').collect();
        (f[2].parse().unwrap(), f[5].to_string())
    };
    for task in ["pendulum", "pendulum-r100", "Mean"] {
        assert!((cell(task, "TD").0 - 25.0).abs() < 1e-9, "{bias}");
        assert!((cell(task, "Ps⁺").0 + 12.5).abs() < 1e-9, "{bias}");
        assert_eq!(cell(task, "TD").1, "false", "no bold: {bias}");
    }
    for figure in [
        "figure-pendulum-return.png",
        "figure-pendulum-calibration-bias.png",
    ] {
        assert!(dir.path().join("report").join(figure).is_file(), "{figure}");
    }
    let ece = std::fs::read_to_string(dir.path().join("report/table-pendulum-calibration-ece.md"))
        .unwrap();
    assert!(
        ece.contains("6.2") && ece.contains("expected calibration error"),
        "{ece}"
    );
}

/// Online multitask runs on native tasks (hand-written as `train --suite native --tasks`
/// leaves them): each task's final return normalised by its best run against the task's
/// own floor, its share of the critic's gradient and its calibration bias, per task; the
/// calibration over training becomes a bias-over-training figure.
#[test]
fn native_multitask_runs_get_task_score_gradient_share_and_bias_tables() {
    let dir = tempfile::tempdir().unwrap();
    let set = "pendulum-r0.01,pendulum-r100";
    // The floor of each task: −W·s per step over 200 steps.
    let floor = |s: f64| -successrl_deep::env::pendulum::WORST_REWARD * s * 200.0;
    for seed in 0..2 {
        for (rule, fraction, share, bias) in [("td", 0.5, 0.9, 0.25), ("psplus", 0.75, 0.5, -0.125)]
        {
            let out = dir
                .path()
                .join(format!("runs/native/{set}/{rule}/seed{seed}"));
            std::fs::create_dir_all(&out).unwrap();
            let run = format!(
                "{{\"env\":\"native/{set}\",\"seed\":{seed},\"tasks\":[\"pendulum-r0.01\",\"pendulum-r100\"]}}"
            );
            std::fs::write(out.join("run.json"), run).unwrap();
            let preset = include_str!("../configs/deep/pendulum.toml")
                .replace("rule = \"psplus\"", &format!("rule = \"{rule}\""))
                .replace("total_steps = 10_000", "total_steps = 100");
            std::fs::write(out.join("config.toml"), preset).unwrap();
            std::fs::write(
                out.join("metrics.csv"),
                "step,phase,eval_return,eval_success\n50,online,10,NaN\n100,online,60,NaN\n",
            )
            .unwrap();
            // The final return is `fraction` of the way from the floor to 0 on both tasks.
            let ret = |s: f64| floor(s) * (1.0 - fraction);
            let tasks = format!(
                "step,task,eval_return,eval_return_std,eval_success,score\n\
                 100,pendulum-r0.01,{},0,NaN,60\n100,pendulum-r100,{},0,NaN,60\n",
                ret(0.01),
                ret(100.0)
            );
            std::fs::write(out.join("tasks.csv"), tasks).unwrap();
            let grads = format!(
                "step,task,critic_grad_norm,critic_grad_share\n\
                 100,pendulum-r0.01,1,{}\n100,pendulum-r100,9,{share}\n",
                1.0 - share
            );
            std::fs::write(out.join("task_gradients.csv"), grads).unwrap();
            let cal = format!(
                "step,task,rows,bias,rmse,ece,mean_prediction,mean_target\n\
                 50,all,10,0.5,0,0.1,0,0\n100,all,10,{bias},0,0.1,0,0\n\
                 100,pendulum-r0.01,5,{bias},0,0.1,0,0\n100,pendulum-r100,5,{},0,0.1,0,0\n",
                2.0 * bias
            );
            std::fs::write(out.join("calibration.csv"), cal).unwrap();
        }
    }
    let o = report(dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |f: &str| std::fs::read_to_string(dir.path().join("report").join(f)).unwrap();
    let cell = |csv: &str, task: &str, agent: &str| -> f64 {
        let line = csv
            .lines()
            .find(|l| l.starts_with(&format!("{task},{agent},")))
            .unwrap_or_else(|| panic!("{task} {agent}: {csv}"));
        line.split(',').nth(2).unwrap().parse().unwrap()
    };
    // Ps⁺ is the best run on both tasks (100); TD got 0.5 / 0.75 of the way: 66.7.
    let scores = read("table-native-task-scores.csv");
    for task in ["pendulum-r0.01", "pendulum-r100", "Mean"] {
        assert!(
            (cell(&scores, task, "Ps⁺") - 100.0).abs() < 1e-9,
            "{scores}"
        );
        assert!(
            (cell(&scores, task, "TD") - 200.0 / 3.0).abs() < 1e-9,
            "{scores}"
        );
    }
    let shares = read("table-native-gradient-share.csv");
    assert!(
        (cell(&shares, "pendulum-r100", "TD") - 90.0).abs() < 1e-9,
        "{shares}"
    );
    assert!(
        (cell(&shares, "pendulum-r0.01", "Ps⁺") - 50.0).abs() < 1e-9,
        "{shares}"
    );
    let bias = read("table-native-task-calibration-bias.csv");
    assert!(
        (cell(&bias, "pendulum-r0.01", "TD") - 25.0).abs() < 1e-9,
        "{bias}"
    );
    assert!(
        (cell(&bias, "pendulum-r100", "Ps⁺") + 25.0).abs() < 1e-9,
        "{bias}"
    );
    // The pooled last row of calibration.csv stands in for calibrate's summary.
    let pooled = read("table-native-calibration-bias.csv");
    assert!(
        (cell(&pooled, "Mean", "TD") - 25.0).abs() < 1e-9,
        "{pooled}"
    );
    // The bias curve's numbers beside its figure: TD's pooled bias 0.5 then 0.25 (× 100).
    let curve = read("figure-native-bias-over-training-pendulum-r0.01+pendulum-r100.csv");
    assert!(
        curve.contains("TD,50,50,50,50\nTD,100,25,25,25\n"),
        "{curve}"
    );
    for figure in [
        "figure-native-task-scores.png",
        "figure-native-gradient-share.png",
        "figure-native-bias-over-training-pendulum-r0.01+pendulum-r100.png",
    ] {
        assert!(dir.path().join("report").join(figure).is_file(), "{figure}");
    }
}

/// Two Pendulum runs (seeds 0, 1) of one config under `runs/`, written by hand.
fn two_seeds(dir: &Path, returns: [f64; 2]) {
    for (seed, r) in returns.into_iter().enumerate() {
        let run = dir.join(format!("runs/pendulum/td/seed{seed}"));
        common::synthetic_run(&run, "td", "3e-4", seed as u64, &[-900.0, r]);
    }
}

/// A symlink loop and a copy of a run count each run once, said in one `note:` line.
#[cfg(unix)]
#[test]
fn a_symlink_loop_and_a_copied_run_count_each_run_once() {
    let dir = tempfile::tempdir().unwrap();
    two_seeds(dir.path(), [-200.0, -300.0]);
    let runs = dir.path().join("runs");
    // A loop back to the top, and a second link straight to a run.
    std::os::unix::fs::symlink(&runs, runs.join("pendulum/loop")).unwrap();
    std::os::unix::fs::symlink(runs.join("pendulum/td/seed0"), runs.join("again")).unwrap();
    // A copy of seed 1 under another name.
    common::copy_dir(
        &runs.join("pendulum/td/seed1"),
        &runs.join("pendulum/td/copy"),
    );
    let o = report(dir.path());
    let e = common::stderr(&o);
    assert!(o.status.success(), "{e}");
    let md = std::fs::read_to_string(dir.path().join("report/table-pendulum.md")).unwrap();
    assert!(md.contains("2 seed(s) per task"), "{md}");
    assert_eq!(
        e.lines().filter(|l| l.starts_with("note:")).count(),
        1,
        "{e}"
    );
    assert!(e.contains("duplicate") && e.contains("copy"), "{e}");
}

/// Final returns of ±1e308 overflow the normalisation: refused, naming the run, not
/// printed as `inf [NaN, NaN]` with exit 0.
#[test]
fn returns_of_1e308_are_refused() {
    for returns in [[1e308, -200.0], [1e308, -1e308]] {
        let dir = tempfile::tempdir().unwrap();
        two_seeds(dir.path(), returns);
        let o = report(dir.path());
        let e = common::stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.starts_with("error:") && e.lines().count() == 1, "{e}");
        assert!(e.contains("seed0") && e.contains("inf"), "{e}");
        assert!(!e.contains("NaN]"), "{e}");
    }
}
