//! The run's outputs for other tools, read back by those tools' own Python libraries (the
//! simulator venv, `deep/python/requirements.txt`): TensorBoard's event reader against
//! `metrics.csv` across a kill and resume, numpy + safetensors against the Rust actor, and
//! the W&B sidecar's protocol (a fake sink; the real `wandb` in an ignored test).

mod common;
use common::{copy_dir, tiny_spec};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use successrl_deep::env::bridge::BridgeOptions;
use successrl_deep::nets::MlpShape;
use successrl_deep::sinks::tensorboard::event_files;
use successrl_deep::train::{load_agent, run};

fn python() -> PathBuf {
    BridgeOptions::from_env().unwrap().python
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("python/tests")
        .join(name)
}

/// Runs a check script; its output is shown on failure.
fn check(args: &[&dyn AsRef<std::ffi::OsStr>]) -> (bool, String) {
    let out = Command::new(python())
        .args(args.iter().map(|a| a.as_ref()))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

/// A kill-like stop: a session runs past its last checkpoint (rows and events at steps
/// 60–100, the checkpoint put back to step 40 as if the process had died before saving
/// again, and a torn record at the end of its event file). The resumed session's
/// `SessionLog.START` makes TensorBoard's reader drop the orphaned steps: it sees every
/// step once, with the values `metrics.csv` ends up with (the resumed session's own
/// `wall_seconds`, which differ from the orphaned ones).
#[test]
fn tensorboard_sees_each_step_once_after_a_kill_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut spec = tiny_spec(&out, 100, 30, 20, 7);
    spec.stop_after = Some(40);
    run(&spec, false, &mut |_| {}).unwrap();
    let saved = dir.path().join("checkpoint-40");
    copy_dir(&out.join("checkpoint"), &saved);
    spec.stop_after = None;
    run(&spec, true, &mut |_| {}).unwrap();
    // The "killed" session: its rows past 40 stay, its later checkpoints are lost.
    fs::remove_dir_all(out.join("checkpoint")).unwrap();
    copy_dir(&saved, &out.join("checkpoint"));
    let files = event_files(&out.join("tb")).unwrap();
    assert_eq!(files.len(), 2, "{files:?}");
    let mut torn = fs::read(files.last().unwrap()).unwrap();
    torn.extend_from_slice(&[42, 0, 0, 0, 0, 0, 0, 0, 1, 2]);
    fs::write(files.last().unwrap(), torn).unwrap();
    run(&spec, true, &mut |_| {}).unwrap();
    assert_eq!(event_files(&out.join("tb")).unwrap().len(), 3);

    let csv = fs::read_to_string(out.join("metrics.csv")).unwrap();
    let steps: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(steps, ["20", "40", "60", "80", "100"]);
    let (ok, text) = check(&[&script("check_tensorboard.py"), &out]);
    assert!(ok, "{text}");
    // Not vacuous: without the reader's purge the orphaned steps are there.
    let (dup, text) = check(&[
        &script("check_tensorboard.py"),
        &out,
        &"--expect-duplicates",
    ]);
    assert!(dup, "{text}");
}

/// `log.tensorboard = false` writes no event files.
#[test]
fn tensorboard_can_be_turned_off() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut spec = tiny_spec(&out, 40, 30, 20, 1);
    spec.config.log.tensorboard = false;
    run(&spec, false, &mut |_| {}).unwrap();
    assert!(!out.join("tb").exists());
}

/// numpy and safetensors alone recompute the Rust actor's deterministic actions from
/// `checkpoint/actor.safetensors` and its metadata (two residual blocks, so every kind of
/// layer is in it).
#[test]
fn actor_safetensors_gives_the_rust_actors_actions() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut spec = tiny_spec(&out, 200, 50, 100, 3);
    spec.config.agent.actor = MlpShape::residual(16, 5);
    run(&spec, false, &mut |_| {}).unwrap();
    let (agent, env) = load_agent(&out, &spec.device).unwrap();
    assert_eq!(env, "pendulum");
    // Pendulum observations (cos θ, sin θ, θ̇) over the circle and the velocity range.
    let obs: Vec<[f32; 3]> = (0..16)
        .map(|i| {
            let th = i as f32 * 0.4 - 3.0;
            [th.cos(), th.sin(), (i as f32 - 8.0)]
        })
        .collect();
    let actions: Vec<Vec<f32>> = obs.iter().map(|o| agent.act_deterministic(o, 0)).collect();
    let cases = dir.path().join("cases.json");
    let json = serde_json::json!({ "obs": obs, "actions": actions });
    fs::write(&cases, json.to_string()).unwrap();
    let actor = out.join("checkpoint/actor.safetensors");
    let (ok, text) = check(&[&script("check_actor_safetensors.py"), &actor, &cases]);
    assert!(ok, "{text}");
}

/// The sidecar's protocol, with the fake sink of `successrl_sim.wandb_sink`: the init
/// line (id, name, the resolved config), then one line per metrics row with its step and
/// every defined column's tag.
#[test]
fn wandb_sidecar_gets_every_row() {
    use successrl_deep::sinks::wandb::Sidecar;
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("fake.jsonl");
    let options = BridgeOptions::from_env().unwrap();
    let mut c = Command::new(&options.python);
    c.args(["-m", "successrl_sim.wandb_sink"])
        .env("PYTHONPATH", &options.package_dir)
        .env("SUCCESSRL_WANDB_FAKE", &fake);
    let init = serde_json::json!({ "id": "abc", "name": "pendulum-td-seed0" });
    let mut s = Sidecar::spawn(c, &init, &dir.path().join("sidecar.log")).unwrap();
    for step in [20, 40] {
        s.send(serde_json::json!({ "step": step, "log": { "eval/return": -step } }));
    }
    s.finish(std::time::Duration::from_secs(30));
    assert!(s.warnings().is_empty(), "{:?}", s.warnings());
    let lines: Vec<serde_json::Value> = fs::read_to_string(&fake)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3, "{lines:?}");
    assert_eq!(lines[0]["init"]["id"], "abc");
    assert_eq!(lines[2]["step"], 40);
    assert_eq!(lines[2]["log"]["eval/return"], -40);
}

/// The real `wandb` (offline mode) on a short run: its offline run directory holds the
/// logged keys. Ignored by default: `wandb` is not in the simulator venv (it adds about
/// 100 MB and 25 s to a fresh install; `deep/python/requirements-wandb.txt` pins it). Run
/// with `SUCCESSRL_PYTHON` naming a Python that has it:
/// `cargo test -p successrl-deep --test logsinks -- --ignored wandb_offline`.
#[test]
#[ignore]
fn wandb_offline_run_holds_the_metrics() {
    // SAFETY: this ignored test runs alone (`--ignored wandb_offline`), so no other
    // thread reads the environment meanwhile.
    unsafe {
        std::env::set_var("WANDB_MODE", "offline");
        std::env::set_var("WANDB_SILENT", "true");
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut spec = tiny_spec(&out, 60, 30, 20, 2);
    spec.config.log.wandb = true;
    run(&spec, false, &mut |_| {}).unwrap();
    let id = fs::read_to_string(out.join("wandb-id")).unwrap();
    let log = fs::read_to_string(out.join("wandb-sidecar.log")).unwrap_or_default();
    let runs: Vec<PathBuf> = fs::read_dir(out.join("wandb"))
        .unwrap_or_else(|e| panic!("no wandb dir ({e}); sidecar log:\n{log}"))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("offline-run-")
        })
        .collect();
    assert_eq!(runs.len(), 1, "{runs:?}\n{log}");
    let data = runs[0].join(format!("run-{}.wandb", id.trim()));
    let bytes = fs::read(&data).unwrap_or_else(|e| panic!("{}: {e}\n{log}", data.display()));
    let text = String::from_utf8_lossy(&bytes);
    for key in ["eval/return", "train/critic_loss", "time/wall_seconds"] {
        assert!(text.contains(key), "{key} not in {}", data.display());
    }
}
