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
