//! The training loop's golden outputs (`tests/golden/run.sh`): every rule on every path of
//! the loop, digested file by file, against the digests recorded on this platform before
//! the loop was refactored into one. Bytes depend on the CPU's SIMD class and the C
//! library (run.json's `platform`), so the recording is per platform; the test is
//! `--ignored` (it needs the simulator venv and records only where it was recorded):
//!
//!   cargo test --test golden -- --ignored
//!
//! `SUCCESSRL_GOLDEN=record` writes this platform's file instead of comparing. A
//! difference prints every differing line: a change that alters results on purpose
//! re-records the file and says why in the commit.

use std::path::Path;
use std::process::Command;
use successrl_deep::platform::Platform;

#[test]
#[ignore = "needs the simulator venv (make setup); compares on the recorded platform only"]
fn the_training_loop_reproduces_its_golden_outputs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let platform = Platform::this();
    let file = root.join(format!(
        "tests/golden/{}-{}.txt",
        platform.simd,
        platform.libc.replace(' ', "-")
    ));
    let work = tempfile::tempdir().unwrap();
    let out = Command::new(root.join("tests/golden/run.sh"))
        .arg(env!("CARGO_BIN_EXE_successrl"))
        .arg(work.path().join("runs"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "run.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got = String::from_utf8(out.stdout).unwrap();
    if std::env::var("SUCCESSRL_GOLDEN").as_deref() == Ok("record") {
        std::fs::write(&file, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&file).unwrap_or_else(|e| {
        panic!(
            "{}: {e}: no golden outputs for this platform (SUCCESSRL_GOLDEN=record records \
             them from a build you trust)",
            file.display()
        )
    });
    let differ: Vec<String> = want
        .lines()
        .zip(got.lines())
        .filter(|(w, g)| w != g)
        .map(|(w, g)| format!("recorded {w}\n     now {g}"))
        .collect();
    assert!(
        differ.is_empty() && want.lines().count() == got.lines().count(),
        "{} of {} digests differ ({} recorded, {} now):\n{}",
        differ.len(),
        want.lines().count(),
        want.lines().count(),
        got.lines().count(),
        differ.join("\n")
    );
}

/// Run directories the previous layout wrote (`tests/golden/old-layout`: a single-task
/// run, an online multitask run and an offline MT80 run with its one-slot replay, each
/// checkpointed mid-run) resume: the metrics rows up to the checkpoint are kept as they
/// were and the run goes on to its new length. (That the resumed bytes equal a whole run
/// of the old code is the golden test's, on the recorded platform.)
#[test]
fn run_directories_of_the_previous_layout_resume() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let old = root.join("tests/golden/old-layout");
    let work = tempfile::tempdir().unwrap();
    let data = old.join("data");
    for (name, steps, extra) in [
        ("single", "300", vec![]),
        ("multitask", "300", vec![]),
        ("mt80", "60", vec!["--offline-data", data.to_str().unwrap()]),
    ] {
        let run = work.path().join(name);
        copy_dir(&old.join(name), &run);
        let before = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_successrl"))
            .args(["train", "--resume", "--steps", steps, "--out"])
            .arg(&run)
            .args(&extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let after = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
        assert!(
            after.starts_with(&before) && after.lines().count() > before.lines().count(),
            "{name}: the old rows are kept and new ones follow:\n{before}\n---\n{after}"
        );
        let last = after.lines().last().unwrap();
        assert!(last.starts_with(&format!("{steps},")), "{name}: {last}");
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        match entry.file_type().unwrap().is_dir() {
            true => copy_dir(&entry.path(), &target),
            false => {
                std::fs::copy(entry.path(), target).unwrap();
            }
        }
    }
}
