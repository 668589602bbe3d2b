//! `successrl train` end to end: a short run writes metrics and a checkpoint, a second
//! fresh run into the same directory is refused, `--resume` continues it, a second writer
//! is refused while the first runs, a run on a
//! benchmark task goes through the simulator bridge, `successrl tasks` lists the suites,
//! and bad input (rule, config key, backend, suite, task) is one clear `error:` line with
//! exit status 2.

mod common;
use common::{SMALL, stderr, successrl};
use std::path::Path;
use std::process::Output;

fn train(dir: &Path, rule: &str, steps: &str, extra: &[&str]) -> Output {
    common::train_small(dir, "run", rule, steps, extra)
}

fn metric_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("run/metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1
}

#[test]
fn a_run_writes_metrics_and_checkpoints_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let o = train(dir.path(), "hl-gauss", "200", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("200 steps; final eval return"), "{stdout}");
    // Off a terminal every evaluation is one plain line (what a log file keeps).
    let evals: Vec<&str> = stdout.lines().filter(|l| l.starts_with("step ")).collect();
    assert_eq!(evals.len(), 2, "{stdout}");
    for line in evals {
        assert!(
            line.contains("/200") && line.contains("eval return") && line.contains("ETA"),
            "{line}"
        );
    }
    assert_eq!(metric_rows(dir.path()), 2);
    let jsonl = std::fs::read_to_string(dir.path().join("run/metrics.jsonl")).unwrap();
    assert_eq!(jsonl.lines().count(), 2);
    assert!(dir.path().join("run/checkpoint/tensors.bin").exists());
    assert!(dir.path().join("run/config.toml").exists());

    let o = train(dir.path(), "hl-gauss", "200", &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));

    let o = train(dir.path(), "hl-gauss", "300", &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(metric_rows(dir.path()), 3);
}

/// The two-hot rule (the lossless-binning control of Section 5.4) through the CLI: a
/// short Pendulum run with 21 atoms, its metrics finite with the mean value readout inside
/// the support `[−R₋, R₊]/(1 − γ)`, and the report names its column by rule and atoms.
#[test]
fn a_two_hot_run_trains_and_is_named_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let o = train(dir.path(), "two-hot", "200", &["--set", "agent.bins=21"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let config = std::fs::read_to_string(dir.path().join("run/config.toml")).unwrap();
    assert!(
        config.contains("rule = \"two-hot\"") && config.contains("bins = 21"),
        "{config}"
    );
    let csv = std::fs::read_to_string(dir.path().join("run/metrics.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (loss, value) = (column("critic_loss"), column("value"));
    // Pendulum's rewards lie in [−WORST_REWARD, 0].
    let gamma = successrl_deep::config::Config::preset("pendulum")
        .unwrap()
        .agent
        .gamma;
    let lo = -successrl_deep::env::pendulum::WORST_REWARD / (1.0 - gamma);
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for row in &rows {
        assert!(row[loss].is_finite() && row[loss] > 0.0, "{csv}");
        assert!(row[value] >= lo && row[value] <= 0.0, "{csv}");
    }
    let report = dir.path().join("report");
    let o = successrl(&[
        "report",
        dir.path().join("run").to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--resamples",
        "200",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(report.join("table-pendulum.md")).unwrap();
    assert!(table.contains("| Two-hot (21 bins) |"), "{table}");
}

#[test]
fn bad_input_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str], &str); 5] = [
        (
            "q-learning",
            &[],
            "invalid value 'q-learning' for '--rule <RULE>'",
        ),
        ("td", &["--backend", "cuda"], "--features cuda"),
        ("td", &["--preset", "atari"], "unknown preset `atari`"),
        (
            "td",
            &["--suite", "d4rl", "--task", "walker"],
            "suite d4rl has no task `walker` (available: hammer, pen",
        ),
        (
            "td",
            &["--suite", "atari", "--task", "pong"],
            "unknown suite `atari`",
        ),
    ];
    for (rule, extra, want) in cases {
        if cfg!(feature = "cuda") && extra.contains(&"cuda") {
            continue; // a CUDA build has the backend
        }
        let o = train(dir.path(), rule, "10", extra);
        assert_eq!(o.status.code(), Some(2), "{rule} {extra:?}");
        let e = stderr(&o);
        assert!(e.starts_with("error: ") && e.contains(want), "{e}");
    }
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[agent]\nlearning_rat = 1e-3\n").unwrap();
    let out = dir.path().join("x");
    let o = successrl(&[
        "train",
        "--rule",
        "td",
        "--config",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("bad.toml") && e.contains("learning_rat"), "{e}");
}

/// A Meta-World task of MT80 trains with the paper's γ = 0.99 (Appendix A.3), not
/// TD-MPC2's 0.95 for 100-step episodes, unless `agent.task_discount=true` asks for it.
#[test]
fn a_suite_task_trains_on_the_real_simulator_with_the_papers_discount() {
    let gamma = |dir: &Path| {
        let config = std::fs::read_to_string(dir.join("run/config.toml")).unwrap();
        let line = config.lines().find(|l| l.starts_with("gamma = ")).unwrap();
        line["gamma = ".len()..].parse::<f64>().unwrap()
    };
    let task = ["--suite", "mt80", "--task", "mw-reach"];
    let dir = tempfile::tempdir().unwrap();
    let o = train(dir.path(), "psplus", "150", &task);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(metric_rows(dir.path()), 2);
    assert_eq!(gamma(dir.path()), 0.99);
    assert!(!stderr(&o).contains("task discount"), "{}", stderr(&o));

    let dir = tempfile::tempdir().unwrap();
    let o = train(
        dir.path(),
        "psplus",
        "150",
        &[&task[..], &["agent.task_discount=true"]].concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(gamma(dir.path()), 0.95);
    assert!(stderr(&o).contains("agent.gamma = 0.95"), "{}", stderr(&o));
}

#[test]
fn tasks_lists_every_suite() {
    let o = successrl(&["tasks"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    for want in [
        "HalfCheetah-v5",
        "quadruped/run",
        "mw-hand-insert",
        "[0, 20]",
        "pads observations to 39 and actions to 6",
    ] {
        assert!(text.contains(want), "missing {want}:\n{text}");
    }
    let mt80_rows = text
        .lines()
        .filter(|l| l.contains("0.990") || l.contains("0.950"))
        .count();
    assert_eq!(mt80_rows, 80);
    let o = successrl(&["tasks", "--suite", "exorl", "--sources"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("reward bounds: analytic"), "{text}");
    let o = successrl(&["tasks", "--suite", "atari"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("unknown suite `atari`"));
}

/// `--tasks` names a set of the suite; a bad set or data that is not multitask is one
/// error line naming the task or the file.
#[test]
fn bad_task_sets_are_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    for (tasks, want) in [("mw-reach,nope", "nope"), ("mw-reach", "at least two")] {
        let o = train(
            dir.path(),
            "td",
            "10",
            &["--suite", "mt80", "--tasks", tasks],
        );
        assert_eq!(o.status.code(), Some(2), "{tasks}");
        let e = stderr(&o);
        assert!(e.contains(want) && e.lines().count() == 1, "{tasks}: {e}");
    }
    let o = successrl(&[
        "train",
        "--rule",
        "td",
        "--suite",
        "mt80",
        "--tasks",
        "all",
        "--preset",
        "mt80",
        "--offline-data",
        "no/such/dir",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no/such/dir"), "{}", stderr(&o));
}

/// One writer per run directory: while a `train` runs, a second `train` or `--resume` on
/// its `--out` is refused naming the holder's pid; once the holder is killed its lock is
/// gone and `--resume` goes on from the last checkpoint.
#[test]
fn a_second_writer_is_refused_while_the_first_runs() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    let out = dir.path().join("run");
    let args = |steps: &str| {
        vec![
            "train".to_string(),
            "--rule".into(),
            "td".into(),
            "--steps".into(),
            steps.into(),
            "--config".into(),
            config.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    let mut first = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(args("1000000"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = first.id().to_string();
    // Wait for its lock and first checkpoint.
    let start = std::time::Instant::now();
    while !(out.join("checkpoint/manifest.json").exists()
        && std::fs::read_to_string(out.join(".lock")).is_ok_and(|t| t.trim() == pid))
    {
        assert!(
            start.elapsed().as_secs() < 120,
            "the first run never checkpointed"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    for extra in [&[][..], &["--resume"][..]] {
        let mut second = args("1000000");
        second.extend(extra.iter().map(|s| s.to_string()));
        let second: Vec<&str> = second.iter().map(String::as_str).collect();
        let o = successrl(&second);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {e}");
        assert!(e.contains(&format!("process {pid}")), "{extra:?}: {e}");
    }
    first.kill().unwrap();
    first.wait().unwrap();
    // Resumed to the length of its last checkpoint, the run is at its end at once.
    let latest = successrl_deep::checkpoint::latest(&out).expect("a checkpoint survives");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(latest.join("state.json")).unwrap()).unwrap();
    let step = state["step"].as_u64().unwrap().to_string();
    let mut resumed = args(&step);
    resumed.push("--resume".into());
    let resumed: Vec<&str> = resumed.iter().map(String::as_str).collect();
    let o = successrl(&resumed);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `successrl tasks | head`: a reader that goes away ends the listing quietly (SIGPIPE, as
/// for other Unix tools), never with a panic.
#[test]
fn a_closed_pipe_ends_a_listing_without_a_panic() {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(["tasks", "--sources"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader is gone before the first line
    let out = child.wait_with_output().unwrap();
    let e = stderr(&out);
    assert!(!e.contains("panicked") && !e.contains("Broken pipe"), "{e}");
}

/// `--set` overrides any config key; the stored config.toml is the run's identity, so
/// `--resume --out DIR` needs nothing else, keeps the run's length unless `--steps` says
/// otherwise, and refuses only flags that contradict the run.
#[test]
fn a_run_resumes_from_its_stored_config_alone() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let run = out.to_str().unwrap();
    let o = train(
        dir.path(),
        "psplus",
        "200",
        &["--set", "agent.learning_rate=0.0005", "--seed", "3"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.contains("learning_rate = 0.0005"), "{config}");
    assert_eq!(metric_rows(dir.path()), 2);

    // Nothing but the directory: the run is at its end (the preset's 10k steps are not
    // taken), so nothing is trained.
    let o = successrl(&["train", "--resume", "--out", run]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        common::stdout(&o).contains("200 steps"),
        "{}",
        common::stdout(&o)
    );
    assert_eq!(metric_rows(dir.path()), 2);
    // --steps runs it on, with the stored rule, seed and --set value.
    let o = successrl(&["train", "--resume", "--out", run, "--steps", "300"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(metric_rows(dir.path()), 3);
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.contains("learning_rate = 0.0005") && config.contains("total_steps = 300"));

    // Flags that contradict the run are refused, each naming what differs.
    let cases: [(&[&str], &str); 5] = [
        (&["--rule", "td"], "agent.rule"),
        (&["--seed", "4"], "seed 3"),
        (&["--suite", "d4rl", "--task", "pen"], "is env pendulum"),
        (&["--preset", "d4rl"], "--preset d4rl: its agent."),
        (
            &["--set", "agent.learning_rate=0.001"],
            "agent.learning_rate = 0.0005",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec!["train", "--resume", "--out", run];
        args.extend_from_slice(extra);
        let o = successrl(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {e}");
        assert!(e.contains(want) && e.lines().count() == 1, "{extra:?}: {e}");
    }
    let o = successrl(&["train", "--resume"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--out DIR"), "{}", stderr(&o));
    let o = successrl(&["train", "--resume", "--out", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("a run directory?"), "{}", stderr(&o));
}

/// A bad --set is one line naming the flag; a start that fails leaves no empty run
/// directory; a run inside the random warm-up says that it learns nothing.
#[test]
fn set_errors_failed_starts_and_warmup_only_runs() {
    let dir = tempfile::tempdir().unwrap();
    for (set, want) in [
        ("agent.batch_sise=3", "batch_sise"),
        ("agent", "expected KEY=VALUE"),
        ("agent.batch_size=-3", "agent.batch_size"),
    ] {
        let o = train(dir.path(), "td", "10", &["--set", set]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{set}: {e}");
        assert!(
            e.contains("--set") && e.contains(want) && e.lines().count() == 1,
            "{set}: {e}"
        );
    }
    let out = dir.path().join("new/deeper/run");
    let o = successrl(&[
        "train",
        "--rule",
        "td",
        "--set",
        "train.protocol=rlpd",
        "--offline-data",
        "no/such/data",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no/such/data"), "{}", stderr(&o));
    assert!(
        !dir.path().join("new").exists(),
        "a failed start left its directory"
    );

    let o = train(dir.path(), "td", "60", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: train.total_steps = 60 is within the random warm-up"),
        "{}",
        stderr(&o)
    );
}

/// SIGTERM (a preemption), SIGUSR1 (Slurm's pre-timeout signal) and SIGINT (Ctrl-C) each
/// checkpoint the run at the step it is on, mid-episode, and end it with status 128 +
/// signal; resumed, it ends bit-identical to an uninterrupted run (weights and every
/// metric but the wall clock).
#[test]
fn a_stop_signal_checkpoints_where_the_run_is_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    let args = |out: &Path| {
        vec![
            "train".to_string(),
            "--rule".into(),
            "psplus".into(),
            "--steps".into(),
            "2000".into(),
            "--config".into(),
            config.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    let reference = dir.path().join("reference");
    let a = args(&reference);
    let o = successrl(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    for (sig, name) in [
        (libc::SIGTERM, "SIGTERM"),
        (libc::SIGUSR1, "SIGUSR1"),
        (libc::SIGINT, "SIGINT"),
    ] {
        let out = dir.path().join(name);
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
            .args(args(&out))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while std::fs::read_to_string(out.join("metrics.csv")).map_or(0, |t| t.lines().count()) < 3
        {
            assert!(start.elapsed().as_secs() < 120, "{name}: no evaluation");
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        // SAFETY: a signal to our own child, which has not been waited for.
        assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(128 + sig), "{name}: {}", stderr(&o));
        let text = String::from_utf8_lossy(&o.stdout);
        let line = text.lines().last().unwrap_or_default();
        assert!(
            line.starts_with(&format!("stopped by {name} at step ")),
            "{line}"
        );
        let step: usize = line
            .split("at step ")
            .nth(1)
            .and_then(|s| s.split('/').next())
            .and_then(|s| s.parse().ok())
            .unwrap();
        let latest = successrl_deep::checkpoint::latest(&out).unwrap();
        let state: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(latest.join("state.json")).unwrap())
                .unwrap();
        assert_eq!(state["step"].as_u64(), Some(step as u64), "{name}");
        assert!((200..2000).contains(&step), "{name}: stopped at {step}");

        let o = successrl(&["train", "--resume", "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        assert_eq!(
            common::reproducible_record(&out),
            common::reproducible_record(&reference),
            "{name}"
        );
    }
}
