//! Evaluation videos on a real simulator: DMC's pendulum/swingup (MT80's
//! `pendulum-swingup`, 500 agent steps, the cheapest MuJoCo model of the registry),
//! rendered offscreen in the bridge's child and encoded there. A recorded evaluation
//! decodes (with PyAV, the encoder's library) to one frame per step plus the frame after
//! the reset, at the asked size; recording leaves the evaluation returns unchanged; only
//! every n-th evaluation is recorded; a resumed run keeps recording.

mod common;

use common::tiny_spec;
use std::fs;
use std::num::NonZeroUsize;
use std::path::Path;
use std::process::Command;
use successrl_deep::env::bridge::{self, BridgeOptions};
use successrl_deep::train::{EvalRow, RunOptions, RunSpec, Video, run_with};

const TASK: &str = "mt80/pendulum-swingup";
/// Agent steps of one episode of `TASK` (the registry's `episode_steps`).
const EPISODE: usize = 500;
const SIZE: (u32, u32) = (64, 48);

fn spec(out: &Path, total: usize) -> RunSpec {
    let mut s = tiny_spec(out, total, 10, 10, 3);
    s.env = TASK.into();
    s.config.train.eval_episodes = 2;
    s.config.train.eval_envs = 2;
    s
}

fn video(every: usize) -> RunOptions {
    RunOptions {
        video: Some(Video {
            every: NonZeroUsize::new(every).unwrap(),
            width: SIZE.0,
            height: SIZE.1,
        }),
    }
}

/// Whether this machine can render. Skips (loudly) only where neither GL library is
/// installed; with one installed, rendering has to work.
fn can_render() -> bool {
    let libs = Command::new("ldconfig").arg("-p").output();
    let listed = libs.map_or(String::new(), |o| String::from_utf8_lossy(&o.stdout).into());
    if !listed.contains("libEGL.so.1") && !listed.contains("libOSMesa.so") {
        eprintln!(
            "\n*** SKIPPED: neither libEGL nor libOSMesa is installed, so MuJoCo cannot \
             render (MUJOCO_GL=egl/osmesa); install libegl1 libegl-mesa0 libgl1-mesa-dri \
             (or libosmesa6) to run the video tests ***\n"
        );
        return false;
    }
    let options = BridgeOptions::from_env().expect("the simulator venv (run `make setup`)");
    bridge::gl_backend(&options).expect("a GL library is installed, so rendering must work");
    true
}

/// Runs and collects every evaluation row.
fn evals(spec: &RunSpec, resume: bool, options: &RunOptions) -> Vec<EvalRow> {
    let mut rows = Vec::new();
    run_with(spec, resume, options, &mut |p| rows.extend(p.eval.clone())).unwrap();
    rows
}

/// Frames, width and height of an MP4, decoded with PyAV.
fn decode(path: &Path) -> (usize, u32, u32) {
    let python = BridgeOptions::from_env().unwrap().python;
    let script = "import av, sys\n\
                  c = av.open(sys.argv[1])\n\
                  s = c.streams.video[0]\n\
                  print(sum(1 for _ in c.decode(s)), s.codec_context.width, s.codec_context.height)";
    let out = Command::new(python)
        .args(["-c", script])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let v: Vec<usize> = text
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    (v[0], v[1] as u32, v[2] as u32)
}

fn videos(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir.join("videos"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn every_second_evaluation_is_recorded_frame_by_frame_without_changing_returns() {
    if !can_render() {
        return;
    }
    let (with, without) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // Evaluations at steps 10, 20, 30 (indices 0, 1, 2): videos of 0 and 2.
    let recorded = evals(&spec(with.path(), 30), false, &video(2));
    let plain = evals(&spec(without.path(), 30), false, &RunOptions::default());
    assert_eq!(recorded.len(), 3);
    for (a, b) in recorded.iter().zip(&plain) {
        assert_eq!(
            (a.eval_return, a.eval_return_std),
            (b.eval_return, b.eval_return_std),
            "step {}",
            a.step
        );
    }
    assert_eq!(videos(with.path()), ["step_10.mp4", "step_30.mp4"]);
    assert!(!without.path().join("videos").exists());
    for name in ["step_10.mp4", "step_30.mp4"] {
        let (frames, w, h) = decode(&with.path().join("videos").join(name));
        assert_eq!(
            frames,
            EPISODE + 1,
            "{name}: the reset frame and one per step"
        );
        assert_eq!((w, h), SIZE, "{name}");
    }
}

#[test]
fn a_resumed_run_keeps_recording_and_clears_unfinished_videos() {
    if !can_render() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut first = spec(dir.path(), 20);
    first.stop_after = Some(10);
    evals(&first, false, &video(1));
    assert_eq!(videos(dir.path()), ["step_10.mp4"]);
    // What a process killed mid-episode leaves.
    fs::write(dir.path().join("videos/step_20.mp4.partial"), b"torn").unwrap();
    let rows = evals(&spec(dir.path(), 20), true, &video(1));
    assert_eq!(rows.iter().map(|r| r.step).collect::<Vec<_>>(), [20]);
    assert_eq!(videos(dir.path()), ["step_10.mp4", "step_20.mp4"]);
    let (frames, ..) = decode(&dir.path().join("videos/step_20.mp4"));
    assert_eq!(frames, EPISODE + 1);
}

#[test]
fn the_native_pendulum_and_odd_frame_sizes_are_refused_before_writing_anything() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let native = tiny_spec(&out, 10, 5, 10, 0);
    let err = run_with(&native, false, &video(1), &mut |_| {}).unwrap_err();
    assert!(
        err.contains("--video") && err.contains("pendulum has no renderer"),
        "{err}"
    );
    assert!(!err.contains('\n'), "{err}");
    let mut odd = video(1);
    odd.video.as_mut().unwrap().width = 63;
    let err = run_with(&spec(&out, 10), false, &odd, &mut |_| {}).unwrap_err();
    assert!(err.contains("63×48") && err.contains("even sides"), "{err}");
    assert!(!out.exists(), "nothing written");
}
