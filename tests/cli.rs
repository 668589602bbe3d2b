//! End-to-end tests of the `successrl` binary: the documented interfaces, and a
//! one-line `error:` with exit status 2 for every kind of bad input.

mod common;
use common::successrl;
use std::path::{Path, PathBuf};
use std::process::Output;
use successrl_tabular::RewardRange;
use successrl_tabular::targets::{
    BetaMoments, CategoricalSupport, beta_target, c51_project, psplus_target, two_hot,
};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Runs the command, expects exit status 2 and exactly one stderr line starting with
/// `error:` that contains every `needle`.
fn assert_bad_input(args: &[&str], needles: &[&str]) {
    let out = successrl(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert_eq!(
        stderr.lines().count(),
        1,
        "{args:?}: not one line: {stderr}"
    );
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for needle in needles {
        assert!(
            stderr.contains(needle),
            "{args:?}: '{needle}' missing from: {stderr}"
        );
    }
}

const GOOD: &str = r#"{"gamma": 0.9, "rewards": [[1.0, -1.0], [0.0, 0.0]],
  "transitions": [[[0.5, 0.5], [1.0, 0.0]], [[0.0, 1.0], [0.0, 1.0]]],
  "terminal": [false, true]}"#;

/// Every bad MDP file gets its own one-line error naming the file and the item.
#[test]
fn bad_mdp_files_are_rejected_with_the_offending_item() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "row_sum.json",
            r#"{"gamma": 0.9, "rewards": [[1.0]], "transitions": [[[0.7]]]}"#,
            &["transitions[0][0]", "sums to 0.7"],
        ),
        (
            "negative.json",
            r#"{"gamma": 0.9, "rewards": [[1.0], [0.0]], "transitions": [[[1.1, -0.1]], [[0.0, 1.0]]]}"#,
            &["transitions[0][0][1] = -0.1", "negative"],
        ),
        (
            "nan.json",
            r#"{"gamma": 0.9, "rewards": [[NaN]], "transitions": [[[1.0]]]}"#,
            &["invalid JSON", "line 1"],
        ),
        (
            "gamma.json",
            r#"{"gamma": 1.0, "rewards": [[1.0]], "transitions": [[[1.0]]]}"#,
            &["gamma = 1", "[0, 1)"],
        ),
        (
            "shape.json",
            r#"{"gamma": 0.5, "rewards": [[1.0, 2.0], [0.0, 0.0]], "transitions": [[[1.0, 0.0], [1.0, 0.0]], [[0.0, 1.0]]]}"#,
            &["transitions[1] has 1 entries, expected 2"],
        ),
        (
            "policy_shape.json",
            r#"{"gamma": 0.5, "rewards": [[1.0]], "transitions": [[[1.0]]], "policy": [[0.5, 0.5]]}"#,
            &["policy[0] has 2 entries, expected 1"],
        ),
        (
            "policy_sum.json",
            r#"{"gamma": 0.5, "rewards": [[1.0, 0.0]], "transitions": [[[1.0], [1.0]]], "policy": [[0.5, 0.6]]}"#,
            &["policy[0] sums to 1.1"],
        ),
        (
            "terminal_moves.json",
            r#"{"gamma": 0.5, "rewards": [[1.0], [0.0]], "transitions": [[[0.0, 1.0]], [[1.0, 0.0]]], "terminal": [false, true]}"#,
            &["state 1 is terminal but not absorbing under action 0"],
        ),
        (
            "terminal_reward.json",
            r#"{"gamma": 0.5, "rewards": [[1.0], [3.0]], "transitions": [[[0.0, 1.0]], [[0.0, 1.0]]], "terminal": [false, true]}"#,
            &["state 1 is terminal", "rewards[1][0] = 3"],
        ),
        (
            "outside_range.json",
            r#"{"gamma": 0.5, "rewards": [[1.0, 5.0]], "transitions": [[[1.0], [1.0]]], "reward_range": [-1.0, 1.0]}"#,
            &["rewards[0][1] = 5 is outside reward_range [-1, 1]"],
        ),
        (
            "empty_range.json",
            r#"{"gamma": 0.5, "rewards": [[1.0]], "transitions": [[[1.0]]], "reward_range": [1.0, 1.0]}"#,
            &["reward_range [1, 1] needs lo < hi"],
        ),
        (
            "all_zero.json",
            r#"{"gamma": 0.5, "rewards": [[0.0]], "transitions": [[[1.0]]]}"#,
            &["reward_range [0, 0]", "give a reward_range"],
        ),
        (
            "excludes_zero.json",
            r#"{"gamma": 0.5, "rewards": [[1.0], [0.0]], "transitions": [[[0.0, 1.0]], [[0.0, 1.0]]], "terminal": [false, true], "reward_range": [0.5, 2.0]}"#,
            &["excludes 0 while state 1 is terminal", "not a probability"],
        ),
        (
            "truncated.json",
            r#"{"gamma": 0.5, "rewards": [[1.0]"#,
            &["invalid JSON", "line 1"],
        ),
        (
            "unknown_key.json",
            r#"{"gama": 0.5, "rewards": [[1.0]], "transitions": [[[1.0]]]}"#,
            &["unknown field `gama`"],
        ),
        (
            "terminal_len.json",
            r#"{"gamma": 0.5, "rewards": [[1.0]], "transitions": [[[1.0]]], "terminal": [false, true]}"#,
            &["terminal has 2 entries, expected 1"],
        ),
    ];
    for (name, text, needles) in cases {
        let path = write(dir.path(), name, text);
        let mut all = vec![*name];
        all.extend_from_slice(needles);
        assert_bad_input(&["solve", path.to_str().unwrap()], &all);
    }
    assert_bad_input(
        &["solve", "/nonexistent/mdp.json"],
        &["/nonexistent/mdp.json", "cannot read"],
    );
}

#[test]
fn solve_json_has_the_documented_keys_and_theorem_4_4_holds() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "good.json", GOOD);
    let out = successrl(&["solve", path.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "value",
        "success",
        "q_value",
        "q_success",
        "theorem_4_4_max_error",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert!(json["theorem_4_4_max_error"].as_f64().unwrap() < 1e-12);
    // Terminal state: V = 0, P = R₋/(R₋+R₊) = 1/2 for the default range [−1, 1].
    assert_eq!(json["value"][1].as_f64().unwrap(), 0.0);
    assert!((json["success"][1].as_f64().unwrap() - 0.5).abs() < 1e-15);
    assert_eq!(json["q_success"][0].as_array().unwrap().len(), 2);
}

#[test]
fn verify_passes_and_reports_every_check_as_json() {
    let out = successrl(&["verify", "--mdps", "8", "--seed", "3", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let checks = json["checks"].as_array().unwrap();
    assert_eq!(checks.len(), successrl_tabular::checks::all().len());
    for c in checks {
        assert!(c["passed"].as_bool().unwrap(), "{c}");
        assert!(c["max_error"].as_f64().unwrap() <= c["tolerance"].as_f64().unwrap());
        assert!(c["name"].is_string());
    }
}

/// The issue's acceptance run: every check passes on 200 random MDPs.
#[test]
fn verify_passes_on_200_random_mdps() {
    let out = successrl(&["verify", "--mdps", "200"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("all 11 checks passed"), "{stdout}");
}

fn csv_rows(out: &Output) -> Vec<Vec<f64>> {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

#[test]
fn targets_command_applies_the_shared_rules() {
    let dir = tempfile::tempdir().unwrap();
    let input = write(
        dir.path(),
        "t.csv",
        "reward,terminal,next\n0.5,0,0.7\n-1,1,0.2\n",
    );
    let range = RewardRange::new(-1.0, 2.0).unwrap();
    let rows = csv_rows(&successrl(&[
        "targets",
        "psplus",
        "--input",
        input.to_str().unwrap(),
        "--gamma",
        "0.9",
        "--reward-range",
        "-1,2",
    ]));
    assert_eq!(rows[0], vec![psplus_target(0.5, false, 0.7, 0.9, range)]);
    assert_eq!(rows[1], vec![psplus_target(-1.0, true, 0.2, 0.9, range)]);

    let td = csv_rows(&successrl(&[
        "targets",
        "td",
        "--input",
        input.to_str().unwrap(),
        "--gamma",
        "0.5",
    ]));
    assert_eq!(td, vec![vec![0.5 + 0.5 * 0.7], vec![-1.0]]);

    let hl = csv_rows(&successrl(&[
        "targets",
        "hl-gauss",
        "--input",
        input.to_str().unwrap(),
        "--gamma",
        "0.5",
        "--v-range",
        "-2,2",
        "--bins",
        "8",
    ]));
    assert_eq!(hl[0].len(), 8);
    assert!((hl[0].iter().sum::<f64>() - 1.0).abs() < 1e-12);

    let c51_in = write(
        dir.path(),
        "c.csv",
        "reward,terminal,p0,p1,p2\n0.5,0,0.2,0.3,0.5\n",
    );
    let out = dir.path().join("out.csv");
    let status = successrl(&[
        "targets",
        "c51",
        "--input",
        c51_in.to_str().unwrap(),
        "--gamma",
        "0.9",
        "--v-range",
        "-1,1",
        "--bins",
        "3",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(status.status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    let got: Vec<f64> = text
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let support = CategoricalSupport::new(-1.0, 1.0, 3).unwrap();
    assert_eq!(
        got,
        c51_project(&[0.5], false, &[0.2, 0.3, 0.5], 0.9, support)
    );
    assert!(text.starts_with("p0,p1,p2\n"));

    let two = csv_rows(&successrl(&[
        "targets",
        "two-hot",
        "--input",
        input.to_str().unwrap(),
        "--gamma",
        "0.5",
        "--v-range",
        "-2,2",
        "--bins",
        "5",
    ]));

    let atoms = CategoricalSupport::new(-2.0, 2.0, 5).unwrap();

    assert_eq!(two[0], two_hot(0.5 + 0.5 * 0.7, atoms));

    assert_eq!(two[1], two_hot(-1.0, atoms));

    let beta_in = write(
        dir.path(),
        "b.csv",
        "reward,terminal,alpha,beta\n0.5,0,3,2\n",
    );
    let beta = csv_rows(&successrl(&[
        "targets",
        "beta",
        "--input",
        beta_in.to_str().unwrap(),
        "--gamma",
        "0.99",
        "--reward-range",
        "-1,2",
        "--nu-floor",
        "4",
    ]));
    let t = beta_target(0.5, false, BetaMoments::of(3.0, 2.0), 0.99, range, 4.0);
    assert_eq!(beta[0], vec![t.mean, t.var, t.nu, t.alpha, t.beta]);
}

#[test]
fn bad_target_inputs_are_rejected_with_the_offending_item() {
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), "good.csv", "reward,terminal,next\n0.5,0,0.7\n");
    let g = good.to_str().unwrap();
    // clap checks the rule and lists the rules (with its usage hint on later lines).
    let o = successrl(&["targets", "sarsa", "--input", g, "--gamma", "0.9"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.starts_with("error: invalid value 'sarsa'") && e.contains("two-hot"),
        "{e}"
    );
    assert_bad_input(
        &["targets", "psplus", "--input", g, "--gamma", "0.9"],
        &["rule psplus needs --reward-range"],
    );
    assert_bad_input(&["targets", "td", "--input", g], &["rule td needs --gamma"]);
    assert_bad_input(
        &["targets", "td", "--input", g, "--gamma", "1.5"],
        &["--gamma 1.5"],
    );
    assert_bad_input(
        &[
            "targets", "td", "--input", g, "--gamma", "0.9", "--bins", "5",
        ],
        &["--bins does not apply to rule td"],
    );
    assert_bad_input(
        &[
            "targets",
            "c51",
            "--input",
            g,
            "--gamma",
            "0.9",
            "--v-range",
            "-1,1",
        ],
        &["rule c51 needs --bins"],
    );
    assert_bad_input(
        &[
            "targets",
            "c51",
            "--input",
            g,
            "--gamma",
            "0.9",
            "--v-range",
            "-1,1",
            "--bins",
            "1",
        ],
        &["--bins", "bins must be at least 2"],
    );
    assert_bad_input(
        &[
            "targets",
            "hl-gauss",
            "--input",
            g,
            "--gamma",
            "0.9",
            "--v-range",
            "1,-1",
            "--bins",
            "4",
        ],
        &["--v-range", "value support [1, -1]"],
    );
    assert_bad_input(
        &[
            "targets",
            "psplus",
            "--input",
            g,
            "--gamma",
            "0.9",
            "--reward-range",
            "2",
        ],
        &["--reward-range '2'", "LO,HI"],
    );
    assert_bad_input(
        &[
            "targets",
            "beta",
            "--input",
            g,
            "--gamma",
            "0.9",
            "--reward-range",
            "-1,1",
        ],
        &["rule beta needs --nu-floor"],
    );
    let rows: &[(&str, &str, &[&str])] = &[
        (
            "word.csv",
            "reward,terminal,next\n0.5,0,0.7\nabc,0,0.1\n",
            &["word.csv", "line 3", "column 'reward'", "'abc'"],
        ),
        (
            "nan.csv",
            "reward,terminal,next\nnan,0,0.7\n",
            &["line 2", "column 'reward'", "not a finite number"],
        ),
        (
            "flag.csv",
            "reward,terminal,next\n0.5,yes,0.7\n",
            &["line 2", "column 'terminal'", "expected 0 or 1"],
        ),
        (
            "column.csv",
            "reward,done,next\n0.5,0,0.7\n",
            &["missing column 'terminal'"],
        ),
        (
            "ragged.csv",
            "reward,terminal,next\n0.5,0\n",
            &["ragged.csv"],
        ),
        (
            "range.csv",
            "reward,terminal,next\n9,0,0.7\n",
            &["line 2", "reward 9 is outside --reward-range [-1, 1]"],
        ),
        (
            "prob.csv",
            "reward,terminal,next\n0.5,0,1.7\n",
            &["line 2", "next = 1.7"],
        ),
    ];
    for (name, text, needles) in rows {
        let path = write(dir.path(), name, text);
        let p = path.to_str().unwrap();
        assert_bad_input(
            &[
                "targets",
                "psplus",
                "--input",
                p,
                "--gamma",
                "0.9",
                "--reward-range",
                "-1,1",
            ],
            needles,
        );
    }
    let c51 = write(
        dir.path(),
        "c51.csv",
        "reward,terminal,p0,p1\n0.5,0,0.5,0.6\n",
    );
    assert_bad_input(
        &[
            "targets",
            "c51",
            "--input",
            c51.to_str().unwrap(),
            "--gamma",
            "0.9",
            "--v-range",
            "-1,1",
            "--bins",
            "2",
        ],
        &["line 2", "sum to 1.1"],
    );
    assert_bad_input(
        &[
            "targets",
            "c51",
            "--input",
            c51.to_str().unwrap(),
            "--gamma",
            "0.9",
            "--v-range",
            "-1,1",
            "--bins",
            "3",
        ],
        &["missing column 'p2'"],
    );
    let beta = write(
        dir.path(),
        "beta.csv",
        "reward,terminal,alpha,beta\n0.5,0,0,2\n",
    );
    assert_bad_input(
        &[
            "targets",
            "beta",
            "--input",
            beta.to_str().unwrap(),
            "--gamma",
            "0.9",
            "--reward-range",
            "-1,1",
            "--nu-floor",
            "4",
        ],
        &["line 2", "alpha = 0"],
    );
    assert_bad_input(
        &[
            "targets",
            "td",
            "--input",
            "/nonexistent.csv",
            "--gamma",
            "0.9",
        ],
        &["/nonexistent.csv", "cannot read"],
    );
}

#[test]
fn bench_solve_runs_at_a_small_size() {
    let out = successrl(&[
        "bench",
        "solve",
        "--states",
        "20,40",
        "--reps",
        "2",
        "--no-numpy",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines().any(|l| l.trim_start().starts_with("40 ")),
        "{text}"
    );
}

/// A small Pendulum-sized `bench update --capture`.
const SMALL_CAPTURED_UPDATE: [&str; 15] = [
    "bench",
    "update",
    "--preset",
    "pendulum",
    "--width",
    "16",
    "--depth",
    "3",
    "--batch",
    "16",
    "--warmup",
    "4",
    "--updates",
    "2",
    "--capture",
];

/// The line of a successful command's report that starts with `prefix`.
fn report_line(out: &std::process::Output, prefix: &str) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no {prefix} line in {text}"))
        .to_string()
}

/// `bench update --capture` on the CPU: the recording is refused, so the "graph" run is the
/// eager update and both distances (graph vs eager, and the eager-vs-eager control) are 0.
#[test]
fn bench_update_capture_compares_with_the_eager_update() {
    let line = report_line(&successrl(&SMALL_CAPTURED_UPDATE), "capture");
    assert!(
        line.contains("graph vs eager: max |Δθ| 0.000e0, ‖Δθ‖/‖θ_eager − θ₀‖ 0.000e0")
            && line.contains("eager vs eager (control): 0.000e0, 0.000e0"),
        "{line}"
    );
}

/// `bench update --capture` raises a warm-up too short for the recording (the timed
/// updates are all replays), reports the first update apart (the cold start), and with
/// `--check-updates` checks the graph on fresh sessions of that many updates.
#[test]
fn bench_update_capture_warms_up_for_the_recording_and_checks_a_short_run() {
    let mut args = SMALL_CAPTURED_UPDATE.to_vec();
    args.extend(["--check-updates", "3"]);
    let out = successrl(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let before = successrl_deep::capture::UPDATES_BEFORE_RECORDING;
    assert!(
        text.contains(&format!("({} warm-up updates took", before + 1))
            && text.contains("--warmup 4 raised for the recording"),
        "{text}"
    );
    assert!(text.lines().any(|l| l.starts_with("cold start")), "{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with("capture"))
        .unwrap_or_else(|| panic!("no capture line in {text}"));
    assert!(
        line.contains(&format!("after {} updates", before + 1 + 3)),
        "{line}"
    );
    let zero = successrl(&[SMALL_CAPTURED_UPDATE.as_slice(), &["--check-updates", "0"]].concat());
    assert!(!zero.status.success());
    assert!(
        String::from_utf8_lossy(&zero.stderr).contains("--check-updates must be at least 1"),
        "{}",
        String::from_utf8_lossy(&zero.stderr)
    );
}

/// `bench update --data`: the multitask agent of a synthetic MT80 set on batches drawn
/// from the dataset while each previous update runs (and with `--serial` after it),
/// against the same agent on batches drawn before the timer; refused with `--python`.
#[test]
fn bench_update_draws_batches_from_a_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("synth");
    let made = successrl(&[
        "data",
        "synth",
        "--transitions",
        "16000",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let bench = |extra: &[&str]| {
        let mut args = SMALL_CAPTURED_UPDATE[..12].to_vec();
        args.extend(["--updates", "3", "--data", data.to_str().unwrap()]);
        args.extend(extra);
        successrl(&args)
    };
    for (extra, how) in [
        (&[][..], "while the device runs the previous update"),
        (&["--serial"][..], "after each update's read (--serial)"),
    ] {
        let line = report_line(&bench(extra), "sampling");
        assert!(
            line.contains(how) && line.contains("% of the") && line.contains("synth"),
            "{line}"
        );
    }
    let refused = bench(&["--python", "python3"]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("--data with --python"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
}

/// PyTorch from `.venv-sb3` (`make bench-sb3-setup`; `make test` makes it).
const TORCH_PYTHON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/.venv-sb3/bin/python");

/// The PyTorch reference (`benches/update_torch.py`): its batched ensemble (`[E, in, out]`
/// weights, one `baddbmm` per layer) computes the loop ensemble's update — same losses
/// over three updates and the same parameters after them — for every head it has, with
/// 4-step targets and gradient clipping; and `bench update --repeats 3 --python` runs it
/// beside the agent (with the preset's n-step and clipping), both timed three times.
#[test]
fn torch_reference_batched_ensemble_matches_the_loop() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/update_torch.py");
    for rule in ["td", "psplus", "psplus-log", "hl-gauss", "c51"] {
        let out = std::process::Command::new(TORCH_PYTHON)
            .args([
                script, "--check", "--rule", rule, "--width", "32", "--depth", "3",
            ])
            .args(["--actor-width", "32", "--batch", "64", "--n-step", "4"])
            .args(["--grad-clip", "1.0", "--bins", "21"])
            .output()
            .expect("the .venv-sb3 python");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && text.contains(&format!("\"check\": \"{rule}\"")),
            "{rule}: {text}{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let mut args = SMALL_CAPTURED_UPDATE[..14].to_vec();
    args.extend(["--repeats", "3", "--python", TORCH_PYTHON]);
    let out = successrl(&args);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.lines().any(|l| l.starts_with("pytorch")) && text.contains("ratio successrl/pytorch"),
        "{text}"
    );
    let repeats = text
        .lines()
        .find(|l| l.starts_with("repeats"))
        .unwrap_or_else(|| panic!("no repeats line in {text}"));
    assert!(repeats.contains("(3 runs of 2 updates"), "{repeats}");
}

/// `bench update --seeds 3`: a population agent's update, reported per update and per
/// seed (three times as many seed-updates), deterministic (the eager re-runs agree to the
/// bit); `--seeds 0` is refused naming the flag.
#[test]
fn bench_update_seeds_times_a_population_update() {
    let args = SMALL_CAPTURED_UPDATE;
    let out = successrl(&[&args[..], &["--seeds", "3"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let number = |prefix: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no {prefix} line in {text}"));
        line[prefix.len()..]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (ups, seed_ups) = (number("successrl"), number("population"));
    assert!(
        (seed_ups - 3.0 * ups).abs() <= 0.01 + 1e-3 * seed_ups,
        "{ups} updates/s vs {seed_ups} seed-updates/s"
    );
    assert!(text.contains("(3 seeds in one agent)"), "{text}");
    assert!(
        text.contains("eager vs eager (control): 0.000e0, 0.000e0"),
        "{text}"
    );
    let out = successrl(&[&args[..], &["--seeds", "0"]].concat());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seeds"));
}

/// `bench layer-norm` on flex: the fused form equals the composed one exactly (every
/// difference printed is zero) and is timed; `SUCCESSRL_LAYER_NORM` refuses a value it
/// does not know, for any command.
#[test]
fn bench_layer_norm_on_flex_and_the_implementation_variable_is_checked() {
    let args = [
        "bench",
        "layer-norm",
        "--backend",
        "flex",
        "--preset",
        "pendulum",
    ];
    let out = successrl(&[&args[..], &["--reps", "2"]].concat());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let differences: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("max |fused - composed|"))
        .collect();
    assert_eq!(differences.len(), 8, "{text}");
    for line in differences {
        assert!(line.contains("composed| 0.000e0"), "{line}");
    }
    assert_eq!(text.matches("speed-up").count(), 2, "{text}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(["tasks"])
        .env("SUCCESSRL_LAYER_NORM", "quick")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("SUCCESSRL_LAYER_NORM=quick"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(["bench", "layer-norm", "--backend", "flex", "--rows", "0"])
        .env("SUCCESSRL_LAYER_NORM", "composed")
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rows"));
}

/// `bench matmul` on the CPU: the three products of a dense layer, each with a positive
/// throughput, and a clear error for an empty shape.
#[test]
fn bench_matmul_times_the_three_products_of_a_dense_layer() {
    let args = ["bench", "matmul", "--rows", "32", "--width", "16"];
    let out = successrl(&[&args[..], &["--reps", "2", "--precision", "bf16"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let rates: Vec<f64> = text
        .lines()
        .filter_map(|l| l.split("successrl").nth(1))
        .map(|r| r.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(rates.len(), 3, "{text}");
    assert!(text.contains("[16x32]·[32x16]"), "{text}");
    assert!(rates.iter().all(|r| *r >= 0.0), "{text}");
    let out = successrl(&["bench", "matmul", "--rows", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rows"));
}
