//! `successrl bench learn` for a few hundred steps on Hopper-v5, with Stable-Baselines3's
//! SAC beside the project's TD agent (the long runs are the benchmark, BENCHMARKS.md):
//! both sides train through the real simulators, evaluate at the same steps over the
//! same reset seeds, and come out in one table and one pair of figures, in the same
//! units; a second call trains nothing. Needs `.venv-sb3` (`make bench-sb3-setup`, which
//! `make test` runs); without it the test fails and says so.

mod common;
use common::{stderr, stdout, successrl};
use std::path::Path;
use std::process::Command;

const SB3_PYTHON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/.venv-sb3/bin/python");

fn rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

#[test]
fn both_sides_learn_in_the_same_units() {
    assert!(
        Path::new(SB3_PYTHON).exists(),
        "{SB3_PYTHON} is missing: `make bench-sb3-setup` makes it"
    );
    let dir = tempfile::tempdir().unwrap();
    let (runs, out) = (dir.path().join("runs"), dir.path().join("fig"));
    let args = [
        "bench",
        "learn",
        "--tasks",
        "hopper",
        "--steps",
        "300",
        "--seeds",
        "1",
        "--eval-every",
        "150",
        "--eval-episodes",
        "2",
        "--learning-starts",
        "100",
        "--with",
        "sb3",
        "--sb3-threads",
        "1",
        "--python",
        SB3_PYTHON,
        "--runs",
        runs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = successrl(&args);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));

    // One row per side, each with a finite return inside what Hopper's reward bounds
    // allow over an episode of at most 1000 steps, and a positive speed.
    let table = rows(&out.join("table.csv"));
    let agents: Vec<&str> = table.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(
        agents,
        ["successrl td (sb3 config)", "SB3 SAC"],
        "{table:?}"
    );
    for r in &table {
        let ret: f64 = r[4].parse().unwrap();
        assert!((-3000.0..=6000.0).contains(&ret), "{r:?}");
        for rate in [&r[8], &r[9]] {
            let rate: f64 = rate.parse().unwrap();
            assert!(rate > 0.0 && rate.is_finite(), "{r:?}");
        }
    }
    // Our mean placed against SB3's interval (one seed: the interval is SB3's return).
    let (ours, sb3): (f64, f64) = (table[0][4].parse().unwrap(), table[1][4].parse().unwrap());
    let want = if ours > sb3 {
        "above"
    } else if ours == sb3 {
        "within"
    } else {
        "below"
    };
    assert_eq!((table[0][7].as_str(), table[1][7].as_str()), (want, "–"));
    let sb3_speed: f64 = table[1][10].parse().unwrap();
    assert_eq!(sb3_speed, 1.0, "SB3 against itself");
    // The Markdown table shows each row's clipped-reward count, as the CSV has it.
    let md = std::fs::read_to_string(out.join("table.md")).unwrap();
    for r in &table {
        let count = format!("| {} |", r[11]);
        assert!(
            md.lines().any(|l| l.contains(&r[1]) && l.ends_with(&count)),
            "{count} for {} in {md}",
            r[1]
        );
    }

    // The same evaluation steps on both sides; wall seconds grow along each curve.
    let curves = rows(&out.join("curves.csv"));
    for agent in agents {
        let mine: Vec<&Vec<String>> = curves.iter().filter(|r| r[1] == agent).collect();
        let steps: Vec<&str> = mine.iter().map(|r| r[3].as_str()).collect();
        assert_eq!(steps, ["150", "300"], "{agent}");
        let walls: Vec<f64> = mine.iter().map(|r| r[5].parse().unwrap()).collect();
        assert!(walls[0] > 0.0 && walls[1] > walls[0], "{agent}: {walls:?}");
    }
    for stem in ["hopper-steps", "hopper-wall"] {
        for ext in ["png", "svg"] {
            let f = out.join(format!("{stem}.{ext}"));
            assert!(
                std::fs::metadata(&f)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                f.display()
            );
        }
    }
    // SB3 ran on the bridge's simulator versions and recorded them.
    let sb3 = std::fs::read_to_string(runs.join("hopper/sb3-sac/seed0/done.json")).unwrap();
    assert!(sb3.contains("\"stable_baselines3\": \"2.9.2\""), "{sb3}");

    // Nothing left to train: a second call only renders, and the table stands.
    let before = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let o = successrl(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("0 to train"), "{}", stdout(&o));
    let after = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let strip = |t: &str| -> Vec<String> {
        // Everything but the speed columns, which are measured.
        t.lines()
            .map(|l| {
                let c: Vec<&str> = l.split(',').collect();
                [&c[..8], &c[11..]].concat().join(",")
            })
            .collect()
    };
    assert_eq!(strip(&before), strip(&after));
}

/// The SB3 side's evaluation reset seeds are the project's own.
#[test]
fn sb3_evaluates_on_the_projects_reset_seeds() {
    let benches = concat!(env!("CARGO_MANIFEST_DIR"), "/benches");
    let cases = [
        (0u64, 0usize, 10usize, 0usize),
        (2, 7, 10, 9),
        (123456789, 19, 5, 4),
    ];
    for (seed, index, episodes, e) in cases {
        let o = Command::new(SB3_PYTHON)
            .current_dir(benches)
            .args([
                "-c",
                &format!(
                    "import learn_sb3; print(learn_sb3.eval_seed({seed}, {index}, {episodes}, {e}))"
                ),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let theirs: u64 = stdout(&o).trim().parse().unwrap();
        assert_eq!(
            theirs,
            successrl_deep::train::eval_seed(seed, index, episodes, e)
        );
    }
}
