//! The bad-input corpus (`tests/corpus/*.toml`): one case per distinct bad item across
//! every command — flags, config keys, MDP, CSV and spec files, run directories,
//! checkpoints and datasets. Each case runs the binary and must end with its expected
//! exit status and a one-line `error:` containing its fragment: never a panic, an abort
//! or exit 0 on nonsense.
//!
//! A case:
//! ```toml
//! [[case]]
//! name = "grid-width-0"                      # unique over the corpus
//! args = ["generate", "grid", "--width", "0", "--height", "3"]
//! stderr = "--width"                         # a fragment of the expected message
//! status = 2                                 # optional, default 2
//! fixture = "run"                            # optional: a copy of a fixture (below) as `run/`
//! patch = [{ file = "run/state.json", replace = ["a", "b"] }] # optional edits of it
//! files = { "c.toml" = "[agent]\nbins = 0\n" } # optional, written last into the case's folder
//! env = { PYTHONPATH = "{dir}" }             # optional, set for the command
//! ```
//! `{dir}` in `args`, `files` and `env` is the case's folder; the command runs in that
//! folder.
//! A patch is `replace = [from, to]` (text, `from` must occur), `truncate = N` (bytes),
//! `write = [offset, "hex"]` or `remove = true`.

mod common;
use common::copy_dir;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CorpusFile {
    case: Vec<Case>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    name: String,
    args: Vec<String>,
    stderr: String,
    #[serde(default = "two")]
    status: i32,
    #[serde(default)]
    files: BTreeMap<String, String>,
    fixture: Option<String>,
    #[serde(default)]
    patch: Vec<Patch>,
    #[serde(default)]
    env: BTreeMap<String, String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Patch {
    file: String,
    replace: Option<[String; 2]>,
    truncate: Option<u64>,
    write: Option<(u64, String)>,
    #[serde(default)]
    remove: bool,
}

fn two() -> i32 {
    2
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_successrl")
}

/// Runs a fixture's setup command, which must succeed.
fn setup(dir: &Path, args: &[&str]) {
    let out = Command::new(bin())
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "fixture {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The fixtures, built once per test process: `run` (a finished 40-step Pendulum run with
/// a checkpoint), `mdp` (a valid MDP file as `mdp.json`) and `dataset` (a small synthetic
/// multitask dataset).
fn fixture(name: &str) -> PathBuf {
    static ROOT: OnceLock<tempfile::TempDir> = OnceLock::new();
    static BUILT: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let root = ROOT.get_or_init(|| tempfile::tempdir().unwrap()).path();
    let mut built = BUILT.lock().unwrap();
    let dir = root.join(name);
    if !built.iter().any(|b| b == name) {
        fs::create_dir_all(&dir).unwrap();
        match name {
            "run" => setup(
                &dir,
                &[
                    "train",
                    "--rule",
                    "psplus",
                    "--steps",
                    "40",
                    "--out",
                    "run",
                    "train.eval_every=20",
                    "train.checkpoint_every=20",
                    "train.random_steps=10",
                    "train.eval_episodes=1",
                    "agent.batch_size=8",
                ],
            ),
            "mdp" => setup(
                &dir,
                &[
                    "generate", "grid", "--width", "3", "--height", "2", "--out", "mdp.json",
                ],
            ),
            "dataset" => setup(
                &dir,
                &[
                    "data",
                    "synth",
                    "--tasks",
                    "mw-reach,walker-run",
                    "--transitions",
                    "400",
                    "--out",
                    "dataset",
                ],
            ),
            other => panic!("unknown fixture `{other}`"),
        }
        built.push(name.to_string());
    }
    dir
}

fn apply(dir: &Path, case: &str, p: &Patch) -> Result<(), String> {
    let path = dir.join(&p.file);
    let fail = |e: std::io::Error| format!("{case}: patch {}: {e}", p.file);
    if let Some([from, to]) = &p.replace {
        let text = fs::read_to_string(&path).map_err(fail)?;
        if !text.contains(from.as_str()) {
            return Err(format!("{case}: patch {}: `{from}` not found", p.file));
        }
        fs::write(&path, text.replacen(from.as_str(), to, 1)).map_err(fail)?;
    }
    if let Some(len) = p.truncate {
        let f = fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(fail)?;
        f.set_len(len).map_err(fail)?;
    }
    if let Some((offset, hex)) = &p.write {
        use std::io::{Seek, SeekFrom, Write};
        let bytes: Vec<u8> = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16))
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{case}: patch hex `{hex}`: {e}"))?;
        let mut f = fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(fail)?;
        f.seek(SeekFrom::Start(*offset)).map_err(fail)?;
        f.write_all(&bytes).map_err(fail)?;
    }
    if p.remove {
        match path.is_dir() {
            true => fs::remove_dir_all(&path).map_err(fail)?,
            false => fs::remove_file(&path).map_err(fail)?,
        }
    }
    Ok(())
}

/// Runs one case; `Err` says what went wrong.
fn check(case: &Case) -> Result<(), String> {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let sub = |s: &str| s.replace("{dir}", &dir.display().to_string());
    // The fixture, its patches, then the case's own files (which may replace a patched
    // path, e.g. a checkpoint directory by a plain file).
    if let Some(f) = &case.fixture {
        let from = fixture(f);
        copy_dir(&from, dir);
    }
    for p in &case.patch {
        apply(dir, &case.name, p)?;
    }
    for (name, text) in &case.files {
        let path = dir.join(name);
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(path, sub(text)).unwrap();
    }
    let args: Vec<String> = case.args.iter().map(|a| sub(a)).collect();
    let mut cmd = Command::new(bin());
    cmd.args(&args).current_dir(dir);
    for (k, v) in &case.env {
        cmd.env(k, sub(v));
    }
    let out = run_bounded(&mut cmd).map_err(|e| format!("{}: {e} ({args:?})", case.name))?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    let first = stderr.lines().next().unwrap_or("");
    let name = &case.name;
    if out.status.code() != Some(case.status) {
        return Err(format!(
            "{name}: exit {:?}, expected {} ({args:?}): {}",
            out.status.code(),
            case.status,
            stderr.trim()
        ));
    }
    if stderr.contains("panicked") || stderr.contains("RUST_BACKTRACE") {
        return Err(format!("{name}: panic: {stderr}"));
    }
    // clap's own usage errors add a `For more information, try '--help'.` hint.
    let lines = stderr.lines().filter(|l| !l.trim().is_empty()).count();
    let clap_hint = stderr.contains("For more information, try '--help'");
    if !first.starts_with("error: ") || (lines != 1 && !clap_hint) {
        return Err(format!("{name}: not one `error:` line: {stderr}"));
    }
    // clap puts the offending argument on a later line of its message.
    let searched = if clap_hint { stderr.as_ref() } else { first };
    if !searched.contains(&sub(&case.stderr)) {
        return Err(format!("{name}: `{}` missing from: {first}", case.stderr));
    }
    Ok(())
}

/// Every case must fail fast: bad input is refused before any work starts.
const CASE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// Runs `cmd` to completion, killing it after [`CASE_TIMEOUT`].
fn run_bounded(cmd: &mut Command) -> Result<std::process::Output, String> {
    use std::process::Stdio;
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let start = std::time::Instant::now();
    while child.try_wait().map_err(|e| e.to_string())?.is_none() {
        if start.elapsed() > CASE_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("still running after {CASE_TIMEOUT:?}"));
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().map_err(|e| e.to_string())
}

fn corpus() -> Vec<(String, Case)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let mut files: Vec<_> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let mut cases = Vec::new();
    for path in files {
        let text = fs::read_to_string(&path).unwrap();
        let file: CorpusFile =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        cases.extend(file.case.into_iter().map(|c| (stem.clone(), c)));
    }
    cases
}

/// Every case of the corpus, run on two threads; all failures are listed at once.
#[test]
fn every_bad_input_gets_its_one_line_error() {
    let cases = corpus();
    let mut names = std::collections::HashSet::new();
    for (file, c) in &cases {
        assert!(names.insert(&c.name), "{file}: duplicate case `{}`", c.name);
    }
    assert!(
        cases.len() >= 250,
        "the corpus holds {} cases, fewer than 250",
        cases.len()
    );
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some((file, case)) = cases.get(i) else {
                        break;
                    };
                    if let Err(e) = check(case) {
                        failures.lock().unwrap().push(format!("{file}.toml: {e}"));
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap();
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
