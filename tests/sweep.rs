//! `successrl sweep` end to end: the paper's run lists (counts, labels, JSON), bad specs as
//! one error line, and `--run` on a small native sweep: it trains every run, skips the
//! finished ones, resumes them when the spec's steps grow, and `report` takes the spec's
//! labels and column order (two agents of one rule stay two columns).

mod common;
use common::{stderr, stdout, successrl};
use std::path::Path;

#[test]
fn the_paper_sweeps_list_the_papers_runs() {
    for (spec, runs) in [
        ("configs/sweeps/paper-d4rl.toml", 130),
        ("configs/sweeps/paper-exorl.toml", 72),
        ("configs/sweeps/paper-mt80.toml", 5),
        ("paper-d4rl", 130),
    ] {
        let o = successrl(&["sweep", spec, "--list"]);
        assert!(o.status.success(), "{spec}: {}", stderr(&o));
        let text = stdout(&o);
        assert_eq!(text.lines().count(), runs, "{spec}");
        for line in text.lines() {
            let fields: Vec<&str> = line.split('\t').collect();
            assert_eq!(fields.len(), 6, "{line}");
            assert!(fields[5].starts_with("successrl train --rule "), "{line}");
            assert!(
                fields[5].contains(&format!("--out {}", fields[4])),
                "{line}"
            );
        }
    }
    let o = successrl(&["sweep", "paper-d4rl", "--list", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let runs: Vec<serde_json::Map<String, serde_json::Value>> =
        serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(runs.len(), 130);
    let keys: Vec<&str> = runs[0].keys().map(String::as_str).collect();
    let mut want = vec!["agent", "command", "out", "seed", "suite", "task"];
    want.sort();
    assert_eq!(keys, want);
    let seeds = |label: &str| {
        runs.iter()
            .filter(|r| r["agent"] == label && r["task"] == "hopper")
            .count()
    };
    assert_eq!((seeds("Ps⁺"), seeds("Ps⁺ β-KL (ν=8)")), (4, 3));
    let mt80 = stdout(&successrl(&["sweep", "paper-mt80", "--list"]));
    assert!(mt80.lines().all(|l| l.contains("--tasks all")), "{mt80}");
}

#[test]
fn bad_specs_are_one_error_line_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    let base = "suite = \"native\"\ntasks = [\"pendulum\"]\npreset = \"pendulum\"\n\
                seeds = 1\nout = \"runs/x\"\n[[agents]]\nlabel = \"TD\"\nname = \"td\"\n\
                rule = \"td\"\n";
    for (text, key) in [
        (base.replace("seeds = 1", "seeds = 1\nwidth = 3"), "width"),
        (base.replace("seeds = 1", "seeds = 0"), "seeds"),
        (base.replace("\"pendulum\"]", "\"cartpole\"]"), "cartpole"),
        (base.replace("rule = \"td\"", "rule = \"dqn\""), "dqn"),
        (
            format!("{base}[[agents]]\nlabel = \"TD\"\nname = \"td2\"\nrule = \"td\"\n"),
            "label",
        ),
        (format!("{base}set = [\"agent.widht=3\"]\n"), "widht"),
    ] {
        std::fs::write(&path, &text).unwrap();
        let o = successrl(&["sweep", path.to_str().unwrap(), "--list"]);
        assert_eq!(o.status.code(), Some(2), "{key}");
        let e = stderr(&o);
        assert_eq!(e.lines().count(), 1, "{key}: {e}");
        assert!(e.contains("bad.toml") && e.contains(key), "{key}: {e}");
    }
    let o = successrl(&["sweep", "no-such-sweep", "--list"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("paper-d4rl"), "{}", stderr(&o));
}

/// `bins` is a setting of the three binned rules, two-hot included; the other rules
/// refuse it.
#[test]
fn two_hot_agents_take_bins() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("two-hot.toml");
    let base = "suite = \"native\"\ntasks = [\"pendulum\"]\npreset = \"pendulum\"\n\
                seeds = 1\nout = \"runs/x\"\n[[agents]]\nlabel = \"Two-hot (101 bins)\"\n\
                name = \"two-hot-101\"\nrule = \"two-hot\"\nbins = 101\n";
    std::fs::write(&path, base).unwrap();
    let o = successrl(&["sweep", path.to_str().unwrap(), "--list"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let list = stdout(&o);
    assert!(
        list.starts_with("native\tpendulum\tTwo-hot (101 bins)\t0\t")
            && list.contains("successrl train --rule two-hot ")
            && list.trim_end().ends_with(" agent.bins=101"),
        "{list}"
    );
    std::fs::write(&path, base.replace("\"two-hot\"", "\"psplus\"")).unwrap();
    let o = successrl(&["sweep", path.to_str().unwrap(), "--list"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("agents[0]") && e.contains(".bins"), "{e}");
}

fn spec(steps: usize) -> String {
    format!(
        "suite = \"native\"\ntasks = [\"pendulum\"]\npreset = \"pendulum\"\nsteps = {steps}\n\
         seeds = 1\nout = \"unused\"\n\
         set = [\"agent.batch_size=16\", \"agent.actor={{width=16,depth=2}}\", \
         \"agent.critic={{width=16,depth=2}}\", \"train.random_steps=50\", \
         \"train.eval_every=100\", \"train.eval_episodes=1\", \"train.checkpoint_every=100\"]\n\
         [[agents]]\nlabel = \"slow Ps⁺\"\nname = \"slow\"\nrule = \"psplus\"\n\
         set = [\"agent.learning_rate=1e-5\"]\n\
         [[agents]]\nlabel = \"fast Ps⁺\"\nname = \"fast\"\nrule = \"psplus\"\nseeds = 2\n"
    )
}

fn run_sweep(spec_path: &Path, out: &Path) -> String {
    let o = successrl(&[
        "sweep",
        spec_path.to_str().unwrap(),
        "--run",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    stdout(&o)
}

#[test]
fn a_sweep_runs_skips_finished_runs_resumes_longer_ones_and_labels_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let (path, out) = (dir.path().join("small.toml"), dir.path().join("runs"));
    std::fs::write(&path, spec(200)).unwrap();
    let first = run_sweep(&path, &out);
    assert!(
        first.contains("3 runs: 0 finished, 3 to train (0 to resume)"),
        "{first}"
    );
    assert_eq!(first.matches("] done ").count(), 3, "{first}");
    let run = out.join("native/pendulum/fast/seed1");
    assert!(run.join("metrics.csv").is_file() && run.join("train.log").is_file());
    assert!(out.join("sweep.toml").is_file());

    let again = run_sweep(&path, &out);
    assert!(again.contains("3 runs: 3 finished, 0 to train"), "{again}");

    std::fs::write(&path, spec(300)).unwrap();
    let longer = run_sweep(&path, &out);
    assert!(longer.contains("3 to train (3 to resume)"), "{longer}");
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(
        metrics.lines().last().unwrap().starts_with("300,"),
        "{metrics}"
    );

    let report = dir.path().join("report");
    let o = successrl(&[
        "report",
        out.to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
        "--resamples",
        "500",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(report.join("table-pendulum.md")).unwrap();
    let header = table
        .lines()
        .find(|l| l.contains("Ps⁺"))
        .unwrap_or_else(|| panic!("{table}"));
    let (slow, fast) = (
        header.find("slow Ps⁺").unwrap(),
        header.find("fast Ps⁺").unwrap(),
    );
    assert!(slow < fast, "the spec's column order: {header}");
}

fn sweep_with_path(args: &[&str], path_var: &str) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_successrl"))
        .arg("sweep")
        .args(args)
        .env("PATH", path_var)
        .output()
        .unwrap()
}

/// `--launch slurm --dry-run` prints the job-array script (one index per run of `--list`,
/// throttled, requeue-able, USR1 before the time limit) and writes nothing; `--index I`
/// trains run I here and `--status` reads it; bad input is one error line with status 2:
/// no sbatch, Slurm options without Slurm, a bad time, a run that exists with another
/// config.
#[test]
fn slurm_launches_print_their_script_and_refuse_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let (path, out) = (dir.path().join("small.toml"), dir.path().join("runs"));
    std::fs::write(&path, spec(100)).unwrap();
    let (spec_arg, out_arg) = (path.to_str().unwrap(), out.to_str().unwrap());
    let o = successrl(&[
        "sweep",
        spec_arg,
        "--out",
        out_arg,
        "--launch",
        "slurm",
        "--dry-run",
        "--partition",
        "debug",
        "--time",
        "00:30:00",
        "--max-parallel",
        "2",
        "--gpus-per-run",
        "1",
        "--sbatch-arg=--account=rl",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let script = stdout(&o);
    for line in [
        "#SBATCH --array=0-2%2",
        "#SBATCH --partition=debug",
        "#SBATCH --time=00:30:00",
        "#SBATCH --gres=gpu:1",
        "#SBATCH --account=rl",
        "#SBATCH --requeue",
        "#SBATCH --signal=B:USR1@180",
    ] {
        assert!(script.lines().any(|l| l == line), "{line}:\n{script}");
    }
    let list = stdout(&successrl(&["sweep", spec_arg, "--out", out_arg, "--list"]));
    for (i, line) in list.lines().enumerate() {
        let run = line.split('\t').nth(4).unwrap();
        let abs = std::path::absolute(run).unwrap();
        assert!(
            script.contains(&format!("  [{i}]={}\n", abs.display())),
            "{i} {run}:\n{script}"
        );
    }
    assert!(
        script.contains("--index \"$SLURM_ARRAY_TASK_ID\""),
        "{script}"
    );
    assert!(!out.exists(), "a dry run writes nothing");

    // Run 0 here, as an array task would; then the status of each run.
    let o = successrl(&["sweep", spec_arg, "--out", out_arg, "--index", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = successrl(&["sweep", spec_arg, "--out", out_arg, "--status"]);
    assert_eq!(o.status.code(), Some(1), "not all finished: {}", stderr(&o));
    let status = stdout(&o);
    let rows: Vec<&str> = status.lines().collect();
    assert!(
        rows[0].contains("finished") && rows[0].contains("step 100/100"),
        "{status}"
    );
    assert!(
        rows[1].contains("not submitted") && rows[1].contains("missing"),
        "{status}"
    );
    assert_eq!(rows[3], "3 runs: 1 finished, 2 not submitted", "{status}");

    let one_line = |o: &std::process::Output, key: &str| {
        let e = stderr(o);
        assert_eq!(o.status.code(), Some(2), "{key}: {e}");
        assert_eq!(e.lines().count(), 1, "{key}: {e}");
        assert!(e.contains(key), "{key}: {e}");
    };
    let no_slurm = dir.path().join("empty-bin");
    std::fs::create_dir(&no_slurm).unwrap();
    let o = sweep_with_path(
        &[spec_arg, "--out", out_arg, "--launch", "slurm"],
        no_slurm.to_str().unwrap(),
    );
    one_line(&o, "no `sbatch` on PATH");
    let o = sweep_with_path(
        &[spec_arg, "--out", out_arg, "--status"],
        no_slurm.to_str().unwrap(),
    );
    assert_eq!(o.status.code(), Some(1), "no submission, no squeue needed");
    for (extra, key) in [
        (&["--run", "--partition", "gpu"][..], "--launch slurm"),
        (
            &["--launch", "slurm", "--dry-run", "--time", "1h"][..],
            "--time 1h",
        ),
        (
            &["--launch", "slurm", "--dry-run", "--time", "2"][..],
            "--signal-before 180",
        ),
        (&["--index", "3"][..], "--index 3: the sweep has 3 runs"),
    ] {
        let mut args = vec![spec_arg, "--out", out_arg];
        args.extend_from_slice(extra);
        let mut all = vec!["sweep"];
        all.extend(args);
        one_line(&successrl(&all), key);
    }
    // The spec now gives run 0 another critic than the one it was trained with.
    let other = spec(100).replace(
        "set = [\"agent.learning_rate=1e-5\"]",
        "set = [\"agent.learning_rate=1e-5\", \"agent.critic.width=32\"]",
    );
    std::fs::write(&path, other).unwrap();
    let o = successrl(&[
        "sweep",
        spec_arg,
        "--out",
        out_arg,
        "--launch",
        "slurm",
        "--dry-run",
    ]);
    one_line(&o, "slow/seed0: this run exists with another config");
}
