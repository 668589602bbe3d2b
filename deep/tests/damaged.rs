//! Damaged files are refused with one line naming the file and the item, never a panic,
//! an abort on allocation or a later error blaming something else: checkpoints (checksums,
//! state.json fields, length fields, non-finite weights) and datasets (empty, sizes that
//! overflow, non-finite values); a run that fails says whether anything can be resumed;
//! resuming twice keeps one metrics row per evaluation.

mod common;
use burn::tensor::Device;
use common::{copy_dir, tiny_spec};
use std::fs;
use std::path::Path;
use successrl_deep::checkpoint::MANIFEST;
use successrl_deep::dataset::writer::{Episode, Writer};
use successrl_deep::dataset::{Dataset, Meta};
use successrl_deep::durable::{Manifest, checksum};
use successrl_deep::train::{RunSpec, load_agent, run};

/// 60 steps, 50 of them random; one evaluation and checkpoint at 60.
fn spec(out: &Path) -> RunSpec {
    tiny_spec(out, 60, 50, 60, 1)
}

/// Rewrites a checkpoint's manifest over its files as they are now, so that a test
/// reaches the checks behind the checksums.
fn reseal(dir: &Path) {
    let path = dir.join(MANIFEST);
    let old: Manifest = serde_json::from_slice(&fs::read(&path).unwrap()).unwrap();
    let new: Manifest = old
        .keys()
        .map(|name| (name.clone(), checksum(&dir.join(name)).unwrap()))
        .collect();
    fs::write(path, serde_json::to_vec_pretty(&new).unwrap()).unwrap();
}

fn put_u64(path: &Path, offset: usize, v: u64) {
    let mut bytes = fs::read(path).unwrap();
    bytes[offset..offset + 8].copy_from_slice(&v.to_le_bytes());
    fs::write(path, bytes).unwrap();
}

fn edit_state(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join("state.json");
    let mut state: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut state);
    fs::write(&path, state.to_string()).unwrap();
}

/// One line that starts with `file: ` and contains every one of `parts`.
fn assert_names(err: &str, file: &Path, parts: &[&str]) {
    assert!(!err.contains('\n'), "one line: {err}");
    assert!(
        err.starts_with(&format!("{}: ", file.display())),
        "names {}: {err}",
        file.display()
    );
    for p in parts {
        assert!(err.contains(p), "`{p}` in: {err}");
    }
}

#[test]
fn damaged_checkpoints_are_refused_naming_the_file_and_item() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    run(&spec(&good), false, &mut |_| {}).unwrap();
    type Damage = fn(&Path);
    let cases: [(&str, Damage, &str, &[&str]); 7] = [
        (
            "empty-obs",
            |d| edit_state(d, |s| s["obs"] = serde_json::json!([])),
            "state.json",
            &["obs has 0 values, env pendulum observes 3"],
        ),
        (
            "step",
            |d| edit_state(d, |s| s["step"] = 900.into()),
            "state.json",
            &["step 900 is beyond the run's length 60"],
        ),
        (
            "field",
            |d| edit_state(d, |s| s["rng"]["word_pos"] = "x".into()),
            "state.json",
            &["rng.word_pos `x`"],
        ),
        (
            "tensor-count",
            |d| put_u64(&d.join("tensors.bin"), 8, 1 << 44),
            "tensors.bin",
            &["tensor count 17592186044416 needs", "the file has"],
        ),
        (
            "replay-length",
            |d| put_u64(&d.join("replay.bin"), 48, 1 << 44),
            "replay.bin",
            &["column obs: length 17592186044416 needs"],
        ),
        (
            "nan-weight",
            |d| {
                let path = d.join("tensors.bin");
                let bytes = fs::read(&path).unwrap();
                let u = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
                let name = u(16) as usize;
                let rank = u(24 + name) as usize;
                let first = 24 + name + 8 + 8 * rank + 8;
                let mut bytes = bytes.clone();
                bytes[first..first + 4].copy_from_slice(&f32::NAN.to_le_bytes());
                fs::write(&path, bytes).unwrap();
            },
            "tensors.bin",
            &["tensor actor/", "holds NaN at index 0"],
        ),
        (
            "adam-moment",
            |d| {
                // The last value of the file is the last Adam tensor's.
                let path = d.join("tensors.bin");
                let mut bytes = fs::read(&path).unwrap();
                let n = bytes.len();
                bytes[n - 4..].copy_from_slice(&f32::INFINITY.to_le_bytes());
                fs::write(&path, bytes).unwrap();
            },
            "tensors.bin",
            &["holds inf"],
        ),
    ];
    for (name, damage, file, parts) in cases {
        let out = tmp.path().join(name);
        copy_dir(&good, &out);
        let dir = out.join("checkpoint");
        damage(&dir);
        // Without a new manifest the manifest's size or checksum catches it.
        let err = run(&spec(&out), true, &mut |_| {}).unwrap_err();
        assert_names(&err, &dir.join(file), &["its manifest says"]);
        reseal(&dir);
        let err = run(&spec(&out), true, &mut |_| {}).unwrap_err();
        assert_names(&err, &dir.join(file), parts);
    }
}

#[test]
fn a_checkpoint_without_its_manifest_is_neither_resumed_nor_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    run(&spec(&out), false, &mut |_| {}).unwrap();
    let manifest = out.join("checkpoint").join(MANIFEST);
    fs::remove_file(&manifest).unwrap();
    let err = run(&spec(&out), true, &mut |_| {}).unwrap_err();
    assert_names(&err, &manifest, &["an unfinished save"]);
    let err = run(&spec(&out), false, &mut |_| {}).unwrap_err();
    assert!(err.contains("damaged run") && !err.contains('\n'), "{err}");
    let err = load_agent(&out, &Device::flex()).err().unwrap();
    assert_names(&err, &manifest, &[]);
}

#[test]
fn a_run_that_fails_says_whether_anything_can_be_resumed() {
    let tmp = tempfile::tempdir().unwrap();
    // The first checkpoint cannot be written (as on a full disk).
    let out = tmp.path().join("first");
    fs::create_dir_all(&out).unwrap();
    fs::write(out.join("checkpoint.tmp"), "in the way").unwrap();
    let err = run(&spec(&out), false, &mut |_| {}).unwrap_err();
    assert!(
        err.starts_with(&format!(
            "stopped at step 60: writing the checkpoint failed: {}: ",
            out.join("checkpoint.tmp").display()
        )) && err.contains("no checkpoint was written, so nothing can be resumed")
            && !err.contains('\n'),
        "{err}"
    );
    let failure = fs::read_to_string(out.join("failure.txt")).unwrap();
    assert_eq!(failure, format!("{err}\n"));

    // A failure after a checkpoint (metrics.csv cannot be replaced) names its step.
    let out = tmp.path().join("later");
    let mut s = spec(&out);
    run(&s, false, &mut |_| {}).unwrap();
    fs::create_dir_all(out.join(".metrics.csv.tmp")).unwrap();
    s.config.train.total_steps = 90;
    s.config.train.eval_every = 30;
    let err = run(&s, true, &mut |_| {}).unwrap_err();
    let kept = format!(
        "the last good checkpoint, step 60, is kept in {}",
        out.join("checkpoint").display()
    );
    assert!(
        err.starts_with("stopped at step 90: ")
            && err.contains("metrics.csv")
            && err.contains(&kept)
            && !err.contains('\n'),
        "{err}"
    );
    let failure = fs::read_to_string(out.join("failure.txt")).unwrap();
    assert_eq!(failure, format!("{err}\n"));
    // Once the cause is gone, the resumed run goes on and the stale failure.txt goes.
    fs::remove_dir(out.join(".metrics.csv.tmp")).unwrap();
    run(&s, true, &mut |_| {}).unwrap();
    assert!(!out.join("failure.txt").exists());
}

#[test]
fn resuming_twice_keeps_one_row_per_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut s = spec(&out);
    s.config.train.eval_every = 20;
    s.config.train.checkpoint_every = 20;
    for (resume, stop) in [
        (false, Some(30)),
        (true, Some(20)),
        (true, None),
        (true, None),
    ] {
        s.stop_after = stop;
        run(&s, resume, &mut |_| {}).unwrap();
    }
    let csv = fs::read_to_string(out.join("metrics.csv")).unwrap();
    let steps: Vec<&str> = csv.lines().map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(steps, ["step", "20", "40", "60"]);
    let jsonl = fs::read_to_string(out.join("metrics.jsonl")).unwrap();
    assert_eq!(jsonl.lines().count(), 3);
}

/// Two episodes of four steps (observation rows 0–4 and 5–9).
fn dataset(dir: &Path) -> Meta {
    let mut w = Writer::create(dir, 3, 1, 1).unwrap();
    for e in 0..2 {
        let obs: Vec<f32> = (0..15).map(|i| (i + e) as f32 / 20.0).collect();
        w.episode(&Episode {
            observations: &obs,
            actions: &[0.5, -0.5, 0.0, 0.25],
            rewards: &[-1.0, -2.0, -0.5, 0.0],
            terminated: &[false; 4],
            truncated: &[false, false, false, true],
            task: 0,
        })
        .unwrap();
    }
    w.finish(None, Default::default()).unwrap()
}

fn write_meta(dir: &Path, meta: &Meta) {
    fs::write(dir.join("meta.json"), serde_json::to_string(meta).unwrap()).unwrap();
}

#[test]
fn damaged_or_empty_datasets_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();

    // No transitions: refused by the loader (which `data inspect` and train call).
    let empty = tmp.path().join("empty");
    let mut meta = dataset(&empty);
    (meta.episodes, meta.transitions) = (0, 0);
    write_meta(&empty, &meta);
    let err = Dataset::open(&empty).err().unwrap();
    assert_names(&err, &empty.join("meta.json"), &["holds no transitions"]);
    let mut s = spec(&tmp.path().join("offline"));
    s.config.train.protocol = "offline".parse().unwrap();
    s.config.train.offline_data = Some(empty.display().to_string());
    let err = run(&s, false, &mut |_| {}).unwrap_err();
    assert_names(&err, &empty.join("meta.json"), &["holds no transitions"]);

    // A width whose size check would wrap around.
    let wide = tmp.path().join("wide");
    let mut meta = dataset(&wide);
    meta.obs_dim = usize::MAX / 2 + 1;
    write_meta(&wide, &meta);
    let err = Dataset::open(&wide).err().unwrap();
    assert_names(&err, &wide.join("meta.json"), &["overflow"]);

    // A NaN observation: file, row, episode and column.
    let nan = tmp.path().join("nan");
    dataset(&nan);
    let path = nan.join("observations.f32");
    let mut bytes = fs::read(&path).unwrap();
    let at = (6 * 3 + 2) * 4;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    fs::write(&path, &bytes).unwrap();
    let err = Dataset::open(&nan).err().unwrap();
    assert_names(
        &err,
        &path,
        &["row 6, episode 1 observation 1: column 2 is NaN"],
    );
    // An infinite reward.
    let inf = tmp.path().join("inf");
    dataset(&inf);
    let path = inf.join("rewards.f64");
    let mut bytes = fs::read(&path).unwrap();
    bytes[5 * 8..6 * 8].copy_from_slice(&f64::INFINITY.to_le_bytes());
    fs::write(&path, &bytes).unwrap();
    let err = Dataset::open(&inf).err().unwrap();
    assert_names(
        &err,
        &path,
        &["row 5, episode 1 step 1: reward inf is not finite"],
    );

    // Any other change to a file: its checksum.
    let flipped = tmp.path().join("flipped");
    dataset(&flipped);
    let path = flipped.join("actions.f32");
    let mut bytes = fs::read(&path).unwrap();
    bytes[0] ^= 1;
    fs::write(&path, &bytes).unwrap();
    let err = Dataset::open(&flipped).err().unwrap();
    assert_names(&err, &path, &["checksum", "damaged"]);
}
