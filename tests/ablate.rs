//! `successrl ablate`: a small grid end to end (CSV, figures, resume without redoing
//! finished cells) and a clear one-line error for each kind of bad config.

use std::path::Path;
use std::process::{Command, Output};

fn successrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

const SMALL: &str = r#"
name = "small"
seeds = 2
[run]
steps = 2000
checkpoints = 4
[[families]]
label = "garnet"
gamma = 0.8
mdp = { kind = "garnet", states = 6, actions = 2, branching = 2 }
[[families]]
label = "grid"
gamma = 0.9
mdp = { kind = "grid", width = 3, height = 3, slip = 0.1, reward = "sparse", goal_terminal = true }
[grid]
rule = ["td", "psplus", "hl-gauss", "c51", "two-hot", "psplus-beta"]
bins = [11]
"#;

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn a_small_grid_runs_writes_results_and_figures_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("out");
    let run = successrl(&[
        "ablate",
        &config,
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    // 2 families × 6 rules × 2 seeds × 4 checkpoints, plus the header.
    assert_eq!(csv.lines().count(), 1 + 2 * 6 * 2 * 4);
    for metric in [
        "value_error",
        "calibration_error",
        "regret",
        "loss",
        "floor_fraction",
    ] {
        assert!(
            out.join(format!("garnet-{metric}.png")).exists(),
            "{metric}"
        );
        assert!(out.join(format!("grid-{metric}.svg")).exists(), "{metric}");
    }
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for column in ["value_error", "calibration_error", "regret", "loss"] {
        let i = header.iter().position(|c| *c == column).unwrap();
        for line in csv.lines().skip(1) {
            let x: f64 = line.split(',').nth(i).unwrap().parse().unwrap();
            assert!(x.is_finite(), "{column} not finite in: {line}");
        }
    }

    // Resume: delete one finished cell; only that cell is redone, the others are kept.
    let cells = out.join("cells");
    let mut files: Vec<_> = std::fs::read_dir(&cells)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let kept = std::fs::metadata(&files[1]).unwrap().modified().unwrap();
    std::fs::remove_file(&files[0]).unwrap();
    let again = successrl(&["ablate", &config, "--out", out.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert!(stderr.contains("24 cells (23 already done)"), "{stderr}");
    assert!(files[0].exists());
    assert_eq!(
        std::fs::metadata(&files[1]).unwrap().modified().unwrap(),
        kept
    );
    // Same seeds, same numbers: only the wall-clock column may differ.
    let without_wall = |text: &str| -> Vec<String> {
        text.lines()
            .map(|l| l.rsplit_once(',').map_or(l, |(head, _)| head).to_string())
            .collect()
    };
    assert_eq!(
        without_wall(&std::fs::read_to_string(out.join("results.csv")).unwrap()),
        without_wall(&csv)
    );

    // --set grows the grid over the file (only the new seed's cells run) …
    let more = successrl(&[
        "ablate",
        &config,
        "--out",
        out.to_str().unwrap(),
        "--set",
        "seeds=3",
    ]);
    let stderr = String::from_utf8_lossy(&more.stderr);
    assert!(more.status.success(), "{stderr}");
    assert!(stderr.contains("36 cells (24 already done)"), "{stderr}");
    // … but cells made with other run settings are never mixed into one results.csv.
    let other = successrl(&[
        "ablate",
        &config,
        "--out",
        out.to_str().unwrap(),
        "--set",
        "run.steps=1000",
    ]);
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert_eq!(other.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("another `run`") && stderr.contains("ablation.toml"),
        "{stderr}"
    );
}

#[test]
fn bad_configs_name_the_offending_key() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &str, &str)] = &[
        ("rule.toml", "\"td\", \"psplus\",", "\"td\", \"sarsa\","),
        ("bins.toml", "bins = [11]", "bins = [1]"),
        ("lr.toml", "bins = [11]", "bins = [11]\nlr = [-0.1]"),
        (
            "empty.toml",
            "rule = [\"td\", \"psplus\", \"hl-gauss\", \"c51\", \"two-hot\", \"psplus-beta\"]",
            "rule = []",
        ),
        ("key.toml", "steps = 2000", "steps = 2000\nstpes = 5"),
    ];
    let expected = [
        "grid.rule: unknown rule 'sarsa'",
        "grid.bins: 1 bins",
        "grid.lr (or run.lr): step size -0.1",
        "grid.rule: the list is empty",
        "unknown field `stpes`",
    ];
    for ((name, from, to), want) in cases.iter().zip(expected) {
        let text = SMALL.replace(from, to);
        assert_ne!(text, SMALL, "{name}: the replacement must apply");
        let path = write(dir.path(), name, &text);
        let out = successrl(&[
            "ablate",
            &path,
            "--out",
            dir.path().join("x").to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{name}: {stderr}");
        assert!(
            stderr.contains(want) && stderr.contains(name),
            "{name}: {stderr}"
        );
    }
}

#[test]
fn beta_targets_plot_reports_the_floor_region() {
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("beta");
    let at_floor = successrl(&[
        "plot",
        "beta-targets",
        "--resolution",
        "20",
        "--next-nu",
        "4",
        "--out",
        stem.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&at_floor.stdout);
    assert!(
        at_floor.status.success(),
        "{}",
        String::from_utf8_lossy(&at_floor.stderr)
    );
    // Bootstrapping from a Beta at the floor always gives ν* below it (see src/plot/beta.rs).
    assert!(
        text.contains("at the floor in 100.0% of the grid"),
        "{text}"
    );
    assert!(stem.with_extension("png").exists() && stem.with_extension("svg").exists());
    let sharp = successrl(&[
        "plot",
        "beta-targets",
        "--resolution",
        "20",
        "--next-nu",
        "100",
        "--out",
        stem.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&sharp.stdout);
    assert!(!text.contains("in 100.0%"), "{text}");
    // The defaults show targets above the floor and a region where it binds.
    let default = successrl(
        &["plot", "beta-targets", "--resolution", "20", "--out"]
            .into_iter()
            .chain([stem.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    let text = String::from_utf8_lossy(&default.stdout);
    assert!(default.status.success(), "{text}");
    assert!(
        text.contains("next ν' = 16") && !text.contains("in 100.0%") && !text.contains("in 0.0%"),
        "{text}"
    );
    let bad = successrl(&[
        "plot",
        "beta-targets",
        "--gamma",
        "1.2",
        "--out",
        stem.to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(2));
}

/// Every grid axis reaches the runs: the same rule with another approximator, step size
/// or sampling gives other numbers.
#[test]
fn grid_axes_change_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let text = SMALL
        .replace("\"td\", \"psplus\", \"hl-gauss\", \"c51\", \"two-hot\", \"psplus-beta\"", "\"td\"")
        .replace(
            "bins = [11]",
            "lr = [0.1, 0.5]\nsampling = [\"generative\", \"behaviour\"]\napproximation = [{ kind = \"tabular\" }, { kind = \"linear\", features = 4 }, { kind = \"mlp\", features = 4, hidden = 8 }]",
        );
    let config = write(dir.path(), "axes.toml", &text);
    let out = dir.path().join("out");
    let run = successrl(&["ablate", &config, "--out", out.to_str().unwrap()]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let (label, step, seed, family, err) = ["label", "step", "seed", "family", "value_error"]
        .map(|c| header.iter().position(|h| *h == c).unwrap())
        .into();
    let finals: Vec<(String, String)> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[step] == "2000" && r[seed] == "0" && r[family] == "garnet")
        .map(|r| (r[label].to_string(), r[err].to_string()))
        .collect();
    assert_eq!(
        finals.len(),
        12,
        "3 approximators × 2 step sizes × 2 samplings"
    );
    let approx = header.iter().position(|h| *h == "approximation").unwrap();
    let kinds: std::collections::BTreeSet<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(approx).unwrap())
        .collect();
    assert_eq!(
        kinds.into_iter().collect::<Vec<_>>(),
        ["linear-d4", "mlp-d4-h8", "tabular"]
    );
    let mut errors: Vec<&String> = finals.iter().map(|(_, e)| e).collect();
    errors.sort();
    errors.dedup();
    assert_eq!(errors.len(), 12, "every cell must differ: {finals:?}");
}

#[test]
fn generated_families_round_trip_through_solve() {
    let dir = tempfile::tempdir().unwrap();
    for (name, args) in [
        (
            "garnet.json",
            vec![
                "generate",
                "garnet",
                "--states",
                "7",
                "--actions",
                "3",
                "--branching",
                "2",
                "--terminal-states",
                "1",
            ],
        ),
        (
            "grid.json",
            vec![
                "generate",
                "grid",
                "--width",
                "3",
                "--height",
                "2",
                "--slip",
                "0.1",
                "--reward",
                "sparse",
                "--goal-terminal",
            ],
        ),
        (
            "scaled.json",
            vec![
                "generate",
                "grid",
                "--width",
                "4",
                "--height",
                "1",
                "--reward-scale",
                "10",
                "--reward-offset",
                "-5",
                "--range",
                "symmetric",
            ],
        ),
    ] {
        let path = dir.path().join(name);
        let mut full = args.clone();
        full.extend(["--seed", "4", "--out", path.to_str().unwrap()]);
        let out = successrl(&full);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let solved = successrl(&["solve", path.to_str().unwrap(), "--json"]);
        assert!(
            solved.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&solved.stderr)
        );
        let json: serde_json::Value = serde_json::from_slice(&solved.stdout).unwrap();
        assert!(
            json["theorem_4_4_max_error"].as_f64().unwrap() < 1e-12,
            "{name}"
        );
    }
    let bad = successrl(&[
        "generate", "grid", "--width", "3", "--height", "3", "--slip", "1.5",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("slip = 1.5"));
}
