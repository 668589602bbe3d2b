//! `successrl plot runs` end to end on hand-written run directories: one line per
//! configuration named by the keys that differ, a real figure, and one-line errors.

mod common;
use common::{stderr, stdout, successrl, synthetic_run};
use std::path::Path;

/// Two configurations (TD at two learning rates), two seeds each.
fn two_groups(root: &Path) {
    for seed in 0..2 {
        let s = seed as f64;
        let dir = |lr: &str| root.join(format!("td-{lr}/seed{seed}"));
        synthetic_run(
            &dir("3e-4"),
            "td",
            "3e-4",
            seed,
            &[-900.0 + s, -400.0, -200.0],
        );
        synthetic_run(
            &dir("1e-3"),
            "td",
            "1e-3",
            seed,
            &[-1000.0, -700.0 - s, -500.0],
        );
    }
}

#[test]
fn groups_by_config_and_names_them_by_the_differing_keys() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    two_groups(&runs);
    let stem = dir.path().join("out/curves");
    // Run directories and a folder holding runs may be mixed; a run named twice counts once.
    let o = successrl(&[
        "plot",
        "runs",
        runs.join("td-3e-4/seed0").to_str().unwrap(),
        runs.to_str().unwrap(),
        "--out",
        stem.to_str().unwrap(),
    ]);
    let out = stdout(&o);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        out.contains("4 run(s), 2 group(s) differing in agent.learning_rate:"),
        "{out}"
    );
    let first = out.find("learning_rate=0.0003 (2 seeds)").expect(&out);
    let second = out.find("learning_rate=0.001 (2 seeds)").expect(&out);
    assert!(
        first < second,
        "groups not in the order of the value: {out}"
    );
    assert!(
        out.contains("wrote ") && out.contains("curves.png"),
        "{out}"
    );
    let png = std::fs::read(stem.with_extension("png")).unwrap();
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
    let svg = std::fs::read_to_string(stem.with_extension("svg")).unwrap();
    for text in [
        "learning_rate=0.0003 (2 seeds)",
        "learning_rate=0.001 (2 seeds)",
        "pendulum: eval_return (mean ± sd over seeds)",
    ] {
        assert!(svg.contains(text), "SVG lacks {text:?}");
    }
    // Two curves, each with its band: at least four filled/stroked paths of data.
    assert!(svg.matches("<polygon").count() >= 2, "no bands");
    assert!(svg.matches("<polyline").count() >= 2, "no lines");

    // Any numeric column; a single run is a group of its own, named by its rule.
    let one = dir.path().join("one");
    let o = successrl(&[
        "plot",
        "runs",
        runs.join("td-1e-3/seed1").to_str().unwrap(),
        "--metric",
        "critic_loss",
        "--out",
        one.to_str().unwrap(),
    ]);
    let out = stdout(&o);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        out.contains("1 group(s) one configuration") && out.contains("rule=td (1 seed)"),
        "{out}"
    );
    assert!(one.with_extension("png").is_file());
}

#[test]
fn bad_runs_are_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    two_groups(&runs);
    let run = runs.join("td-3e-4/seed0");
    let out = dir.path().join("p");
    let plot = |extra: &[&str]| {
        let mut args = vec!["plot", "runs", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = successrl(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        e
    };
    let e = plot(&[run.to_str().unwrap(), "--metric", "nope"]);
    assert!(
        e.contains("--metric nope") && e.contains("eval_return, eval_return_std"),
        "{e}"
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = plot(&[empty.to_str().unwrap()]);
    assert!(e.contains("not a run directory"), "{e}");
    let metrics = run.join("metrics.csv");
    let text = std::fs::read_to_string(&metrics).unwrap();
    std::fs::write(&metrics, text.replace("-400", "x")).unwrap();
    let e = plot(&[run.to_str().unwrap()]);
    assert!(e.contains("metrics.csv: line 3"), "{e}");
    std::fs::write(&metrics, text.lines().next().unwrap()).unwrap();
    let e = plot(&[run.to_str().unwrap()]);
    assert!(e.contains("no evaluations"), "{e}");
    std::fs::remove_file(&metrics).unwrap();
    let e = plot(&[run.to_str().unwrap()]);
    assert!(e.contains("no metrics.csv"), "{e}");
    assert!(!out.with_extension("png").exists());
}

/// The rule `report` uses: a copy of a run, or a symlink loop back to it, is one seed.
#[cfg(unix)]
#[test]
fn a_copied_run_and_a_symlink_loop_count_once() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    two_groups(&runs);
    common::copy_dir(&runs.join("td-1e-3/seed1"), &runs.join("td-1e-3/copy"));
    std::os::unix::fs::symlink(&runs, runs.join("td-1e-3/loop")).unwrap();
    let stem = dir.path().join("out/curves");
    let o = successrl(&[
        "plot",
        "runs",
        runs.to_str().unwrap(),
        "--out",
        stem.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.starts_with("4 run(s), 2 group(s)"), "{out}");
    // The first found in name order is kept: `copy` before `seed1`.
    assert!(
        out.contains("td-1e-3/copy") && !out.contains("td-1e-3/seed1"),
        "{out}"
    );
    let e = stderr(&o);
    assert!(e.starts_with("note:") && e.lines().count() == 1, "{e}");
    assert!(e.contains("seed1 (= ") && e.contains("copy)"), "{e}");
}
