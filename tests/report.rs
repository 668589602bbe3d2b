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
