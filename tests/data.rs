//! `successrl data` end to end, and each protocol of Appendix A run from the CLI on
//! collected or imported data: RLPD (50/50 batches) on a Minari dataset collected on
//! D4RL's hopper, offline→online on ExORL-layout data collected on walker-run, and the
//! offline MT80 protocol on a TD-MPC2 chunk (one task of it, at its native widths).

mod common;
use common::{stderr, stdout, successrl};
use std::path::Path;

const SMALL: &str = "[agent]\nbatch_size = 32\nactor = { width = 16, depth = 3 }\n\
critic = { width = 16, depth = 3 }\n[train]\nrandom_steps = 50\neval_every = 100\n\
eval_episodes = 1\ncheckpoint_every = 100\n";

fn ok(args: &[&str]) -> String {
    let o = successrl(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    stdout(&o)
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A short run of `protocol` on `suite/task` from the dataset `data`; returns the
/// phases of its metric rows.
fn train(dir: &Path, suite: &str, task: &str, data: &Path, protocol: &str) -> Vec<String> {
    let config = dir.join(format!("{protocol}.toml"));
    let ratio = if protocol == "rlpd" { 0.5 } else { 0.0 };
    std::fs::write(
        &config,
        format!("{SMALL}protocol = \"{protocol}\"\noffline_steps = 100\noffline_ratio = {ratio}\n"),
    )
    .unwrap();
    let out = dir.join(format!("run-{protocol}"));
    let args = [
        "train",
        "--rule",
        "psplus",
        "--suite",
        suite,
        "--task",
        task,
        "--steps",
        "200",
        "--config",
        path(&config),
        "--offline-data",
        path(data),
        "--out",
        path(&out),
    ];
    ok(&args);
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().to_string())
        .collect()
}

#[test]
fn rlpd_on_a_collected_minari_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("minari");
    let said = ok(&[
        "data",
        "collect",
        "--suite",
        "d4rl",
        "--task",
        "hopper",
        "--episodes",
        "3",
        "--out",
        path(&root),
    ]);
    assert!(
        said.contains("3 episodes") && said.contains("successrl data import"),
        "{said}"
    );
    let source = root.join("successrl/hopper/random-v0");
    assert!(
        source.join("data/metadata.json").exists(),
        "a real Minari dataset"
    );
    let data = dir.path().join("hopper");
    ok(&[
        "data",
        "import",
        path(&source),
        "--format",
        "minari",
        "--suite",
        "d4rl",
        "--task",
        "hopper",
        "--out",
        path(&data),
    ]);
    // The same dataset by its Minari id, looked up under MINARI_DATASETS_PATH.
    let by_id = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args([
            "data",
            "import",
            "successrl/hopper/random-v0",
            "--format",
            "minari",
        ])
        .args(["--out", path(&dir.path().join("by-id"))])
        .env("MINARI_DATASETS_PATH", &root)
        .output()
        .unwrap();
    assert!(by_id.status.success(), "{}", stderr(&by_id));
    assert!(
        String::from_utf8_lossy(&by_id.stdout).contains("without --task the rewards were checked"),
        "{}",
        String::from_utf8_lossy(&by_id.stdout)
    );
    assert_eq!(
        std::fs::read(dir.path().join("by-id/observations.f32")).unwrap(),
        std::fs::read(data.join("observations.f32")).unwrap()
    );
    let shown = ok(&["data", "inspect", path(&data)]);
    for needle in [
        "episodes      3",
        "observations  11 floats",
        "actions       3 floats",
        "ref scores    min -20.272305",
        "inside the range of d4rl/hopper (0 clipped at import)",
    ] {
        assert!(shown.contains(needle), "{needle} in\n{shown}");
    }
    assert_eq!(
        train(dir.path(), "d4rl", "hopper", &data, "rlpd"),
        ["online", "online"]
    );
    // The trained actor collects the next dataset (expert-like data for D4RL).
    let said = ok(&[
        "data",
        "collect",
        "--suite",
        "d4rl",
        "--task",
        "hopper",
        "--policy",
        path(&dir.path().join("run-rlpd")),
        "--episodes",
        "2",
        "--out",
        path(&root),
    ]);
    assert!(said.contains("successrl/hopper/policy-v0"), "{said}");
    let o = successrl(&[
        "data",
        "import",
        path(&root.join("successrl/hopper/policy-v0")),
        "--format",
        "minari",
        "--suite",
        "d4rl",
        "--task",
        "halfcheetah",
        "--out",
        path(&dir.path().join("wrong")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o)
            .contains("11-d observations and 3-d actions, task d4rl/halfcheetah has 17 and 6"),
        "{}",
        stderr(&o)
    );
    assert!(!dir.path().join("wrong").exists());
    // The dataset belongs to hopper: another task is refused by name.
    let o = successrl(&[
        "train",
        "--rule",
        "td",
        "--suite",
        "d4rl",
        "--task",
        "halfcheetah",
        "--steps",
        "10",
        "--config",
        path(&dir.path().join("rlpd.toml")),
        "--offline-data",
        path(&data),
        "--out",
        path(&dir.path().join("x")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("imported for d4rl/hopper"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn offline_to_online_on_collected_exorl_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("datasets");
    ok(&[
        "data",
        "collect",
        "--suite",
        "exorl",
        "--task",
        "walker-run",
        "--episodes",
        "1",
        "--out",
        path(&root),
    ]);
    let data = dir.path().join("walker-run");
    ok(&[
        "data",
        "import",
        path(&root.join("walker/random/buffer")),
        "--format",
        "exorl",
        "--suite",
        "exorl",
        "--task",
        "walker-run",
        "--out",
        path(&data),
    ]);
    let shown = ok(&["data", "inspect", path(&data)]);
    assert!(
        shown.contains("transitions   1000") && shown.contains("relabelled"),
        "{shown}"
    );
    assert_eq!(
        train(dir.path(), "exorl", "walker-run", &data, "offline-online"),
        ["offline", "online"]
    );
}

#[test]
fn offline_mt80_on_a_tdmpc2_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let chunk = Path::new(env!("CARGO_MANIFEST_DIR")).join("deep/tests/data/tdmpc2/chunk_0.pt");
    let data = dir.path().join("mt80");
    let import = [
        "data",
        "import",
        path(&chunk),
        "--format",
        "tdmpc2",
        "--out",
    ];
    // Rows 4 and 5 of the fixture have rewards above their dm_control tasks' [0, 2].
    let o = successrl(&[&import[..], &[path(&data)]].concat());
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: ")
            && err.trim_end().lines().count() == 1
            && err.contains("chunk_0.pt: row 4: key 'rewards': step 0 is 4.0078125")
            && err.contains("of mt80/walker-run-backwards")
            && err.contains("--clip-rewards"),
        "{err}"
    );
    assert!(!data.exists());
    let said = ok(&[&import[..], &[path(&data), "--clip-rewards"]].concat());
    assert!(said.contains("note: 200 rewards were outside"), "{said}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["clipped_rewards"], 200);
    let shown = ok(&["data", "inspect", path(&data)]);
    assert!(shown.contains("of 80 slots hold data"), "{shown}");
    assert!(
        shown.contains(
            "reward range  all 600 rewards inside the range of each episode's MT80 task (200 \
             clipped at import)"
        ),
        "{shown}"
    );
    assert_eq!(
        train(dir.path(), "mt80", "walker-stand", &data, "offline"),
        ["offline", "offline"]
    );
}

#[test]
fn bad_data_commands_are_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing-here");
    let out = dir.path().join("out");
    for (args, needle) in [
        (
            vec![
                "data",
                "import",
                path(&missing),
                "--format",
                "minari",
                "--out",
                path(&out),
            ],
            "nothing-here: no such file",
        ),
        (vec!["data", "inspect", path(&missing)], "not a dataset"),
        (
            vec![
                "data",
                "collect",
                "--suite",
                "mt80",
                "--task",
                "mw-reach",
                "--episodes",
                "1",
                "--out",
                path(&out),
            ],
            "repeats each action 2 times",
        ),
        (
            vec![
                "data",
                "collect",
                "--suite",
                "exorl",
                "--task",
                "walker-run",
                "--episodes",
                "1",
                "--format",
                "minari",
                "--out",
                path(&out),
            ],
            "needs a gymnasium task",
        ),
    ] {
        let o = successrl(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = stderr(&o);
        assert!(
            err.starts_with("error: ") && err.contains(needle),
            "{args:?}: {err}"
        );
    }
    assert!(!out.exists());
}
