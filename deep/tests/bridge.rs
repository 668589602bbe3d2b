//! The simulator bridge against real child processes (the venv from `make setup`):
//! gymnasium's Pendulum-v1 through the pipe follows the same dynamics as the native
//! implementation, seeded rollouts repeat exactly, and children that crash, hang, send
//! garbage or non-finite values end in a clear error with no process left behind, and
//! a child that is done is reaped when the bridge is dropped.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use successrl_deep::env::bridge::{Bridge, BridgeOptions};
use successrl_deep::env::pendulum::Pendulum;
use successrl_deep::env::{Environment, suites};

fn options() -> BridgeOptions {
    BridgeOptions::from_env().expect("the simulator venv (run `make setup`)")
}

fn start(suite: &str, task: &str) -> Bridge {
    Bridge::start(&suites::find(suite, task).unwrap(), &options()).unwrap()
}

/// Whether a process exists (running or a zombie nobody reaped).
fn exists(pid: u32) -> bool {
    PathBuf::from(format!("/proc/{pid}")).exists()
}

#[test]
fn bridged_gymnasium_pendulum_follows_the_native_dynamics() {
    let mut bridged = start("debug", "pendulum");
    let mut native = Pendulum::new();
    let obs = bridged.reset(11).unwrap();
    let theta = (obs[1] as f64).atan2(obs[0] as f64);
    native.restore(&[theta, obs[2] as f64, 0.0]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for t in 0..30 {
        let a = [rng.random_range(-1.0f32..1.0)];
        let (b, n) = (bridged.step(&a).unwrap(), native.step(&a).unwrap());
        // The bridge's start state is the float32 observation, so the two drift apart
        // by float32 rounding only.
        for (x, y) in b.obs.iter().zip(&n.obs) {
            assert!((x - y).abs() < 1e-4, "step {t}: {:?} vs {:?}", b.obs, n.obs);
        }
        assert!((b.reward - n.reward).abs() < 1e-3, "step {t}");
        assert_eq!((b.terminated, b.truncated), (false, false));
    }
}

#[test]
fn episodes_truncate_at_the_registry_length_and_seeded_rollouts_repeat() {
    let rollout = || {
        let mut env = start("debug", "pendulum");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut trace = env.reset(3).unwrap();
        let mut steps = 0;
        loop {
            let s = env.step(&[rng.random_range(-1.0f32..1.0)]).unwrap();
            steps += 1;
            trace.extend(&s.obs);
            trace.push(s.reward as f32);
            if s.truncated {
                assert!(!s.terminated);
                break;
            }
        }
        (steps, trace)
    };
    let (steps, first) = rollout();
    assert_eq!(steps, 200);
    assert_eq!(rollout().1, first, "same seed, same actions");
    let mut env = start("debug", "pendulum");
    assert_ne!(env.reset(4).unwrap(), first[..3], "another seed");
    let pid = env.pid();
    drop(env);
    assert!(
        !exists(pid),
        "child {pid} left behind after the bridge was dropped"
    );
}

fn faulty(task: &str, timeout: Duration) -> String {
    let mut options = options();
    options.step_timeout = timeout;
    let mut env = Bridge::start(&suites::find("debug", task).unwrap(), &options).unwrap();
    env.reset(0).unwrap();
    let started = Instant::now();
    let err = (0..100)
        .find_map(|_| env.step(&[0.1]).err())
        .expect("the faulty child fails by step 50");
    assert!(started.elapsed() < timeout + Duration::from_secs(10));
    // Once failed, the bridge refuses further use with the same message.
    assert_eq!(env.step(&[0.1]).unwrap_err(), err);
    let pid = env.pid();
    assert!(!exists(pid), "child {pid} was not reaped");
    drop(env);
    eprintln!("{err}");
    err
}

#[test]
fn a_crashing_child_is_reported_with_its_stderr() {
    let e = faulty("crash", Duration::from_secs(30));
    assert!(
        e.contains("debug/crash") && e.contains("episode step 50"),
        "{e}"
    );
    assert!(e.contains("deliberate crash"), "stderr tail missing: {e}");
}

#[test]
fn a_hanging_child_times_out_and_is_killed() {
    let e = faulty("hang", Duration::from_secs(2));
    assert!(e.contains("did not answer within 2 s"), "{e}");
    assert!(e.contains("deliberate hang"), "{e}");
}

#[test]
fn non_finite_values_and_garbage_frames_are_refused() {
    let e = faulty("nan", Duration::from_secs(30));
    assert!(e.contains("non-finite reward NaN"), "{e}");
    let e = faulty("garbage", Duration::from_secs(30));
    assert!(e.contains("malformed frame"), "{e}");
}

#[test]
fn a_missing_interpreter_says_how_to_make_it() {
    let mut o = options();
    o.python = PathBuf::from("/nonexistent/python");
    let e = Bridge::start(&suites::find("debug", "pendulum").unwrap(), &o)
        .err()
        .unwrap();
    assert!(e.contains("cannot start /nonexistent/python"), "{e}");
}

#[test]
fn a_simulator_disagreeing_with_the_registry_is_refused() {
    let mut task = suites::find("debug", "pendulum").unwrap();
    task.obs_dim = 4;
    let e = Bridge::start(&task, &options()).err().unwrap();
    assert!(
        e.contains("3-d observations") && e.contains("says 4"),
        "{e}"
    );
}
