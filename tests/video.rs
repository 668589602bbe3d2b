//! `successrl train --video N`: a run on a simulator task writes
//! `RUN/videos/step_STEP.mp4` at the default size and keeps doing so after `--resume`
//! (the flag is an option of the process, not of the run); a bad value, the native
//! pendulum, a multitask run and a machine whose GL backend cannot render are each one
//! `error:` line with exit status 2, before anything is written.

mod common;
use common::{stderr, successrl};
use std::path::Path;
use std::process::{Command, Output};

const SMALL: &str = "[agent]\nbatch_size = 16\nactor = { width = 8, depth = 2 }\n\
critic = { width = 8, depth = 2 }\n[train]\nrandom_steps = 10\neval_every = 10\n\
eval_episodes = 1\ncheckpoint_every = 10\n";

fn args<'a>(dir: &'a Path, steps: &'a str, extra: &[&'a str]) -> Vec<String> {
    let config = dir.join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    let mut args: Vec<String> = ["train", "--rule", "td", "--steps", steps, "--config"]
        .map(String::from)
        .into();
    args.push(config.to_str().unwrap().into());
    args.push("--out".into());
    args.push(dir.join("run").to_str().unwrap().into());
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn train(dir: &Path, steps: &str, extra: &[&str]) -> Output {
    let args = args(dir, steps, extra);
    successrl(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn one_error_line(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(e.lines().count(), 1, "not one line: {e}");
    assert!(e.starts_with("error: "), "{e}");
    for needle in needles {
        assert!(e.contains(needle), "'{needle}' missing from: {e}");
    }
}

const TASK: [&str; 4] = ["--suite", "mt80", "--task", "pendulum-swingup"];

#[test]
fn bad_video_requests_are_one_error_line_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    for bad in ["0", "abc", "1.5"] {
        let o = train(dir.path(), "10", &["--video", bad]);
        one_error_line(&o, &[&format!("--video {bad}"), "≥ 1"]);
    }
    let o = train(dir.path(), "10", &["--video", "1"]);
    one_error_line(&o, &["--video", "pendulum has no renderer"]);
    let o = train(
        dir.path(),
        "10",
        &["--suite", "mt80", "--tasks", "mt30", "--video", "1"],
    );
    one_error_line(&o, &["--video", "multitask"]);
    assert!(!dir.path().join("run").exists());
}

/// EGL's library without a driver (glvnd finds no vendor): the run stops at its start.
#[test]
fn a_machine_that_cannot_render_fails_at_the_start_naming_mujoco_gl() {
    let dir = tempfile::tempdir().unwrap();
    let mut extra = TASK.to_vec();
    extra.extend(["--video", "1"]);
    let o = Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(args(dir.path(), "10", &extra))
        .env("MUJOCO_GL", "egl")
        .env("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent")
        .output()
        .unwrap();
    one_error_line(&o, &["--video", "MUJOCO_GL=egl", "EGL", "OSMesa"]);
    assert!(!dir.path().join("run").exists());
}

#[test]
fn a_run_records_at_the_default_size_and_keeps_recording_after_resume() {
    let listed = Command::new("ldconfig").arg("-p").output().unwrap();
    let listed = String::from_utf8_lossy(&listed.stdout);
    if !listed.contains("libEGL.so.1") && !listed.contains("libOSMesa.so") {
        eprintln!(
            "\n*** SKIPPED: neither libEGL nor libOSMesa is installed, so MuJoCo cannot \
             render (MUJOCO_GL=egl/osmesa) ***\n"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut extra = TASK.to_vec();
    extra.extend(["--video", "1"]);
    let o = train(dir.path(), "10", &extra);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut resume = extra.clone();
    resume.push("--resume");
    let o = train(dir.path(), "20", &resume);
    assert!(o.status.success(), "{}", stderr(&o));
    let videos = dir.path().join("run/videos");
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv-sim/bin/python");
    for step in [10, 20] {
        let path = videos.join(format!("step_{step}.mp4"));
        let script = "import av, sys; s = av.open(sys.argv[1]).streams.video[0]; \
                      print(s.codec_context.width, s.codec_context.height, s.frames)";
        let o = Command::new(&python)
            .args(["-c", script])
            .arg(&path)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}: {}", path.display(), stderr(&o));
        // 500 steps of the task plus the frame after the reset.
        assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "256 256 501");
    }
}
