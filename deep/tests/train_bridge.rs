//! The training loop on simulators served through the bridge: one short online run per
//! suite of Appendix A on the real simulator, evaluation in parallel children giving the
//! same result as one child, and a child that crashes mid-run stopping the run with its
//! last checkpoint intact and resumable.

use burn::tensor::Device;
use std::fs;
use std::path::Path;
use successrl_deep::checkpoint;
use successrl_deep::config::Config;
use successrl_deep::nets::MlpShape;
use successrl_deep::train::{RunSpec, run};

fn spec(env: &str, steps: usize, out: &Path) -> RunSpec {
    let mut config = Config::preset("pendulum").unwrap();
    config.agent.rule = "psplus".parse().unwrap();
    config.agent.batch_size = 16;
    let small = MlpShape::residual(16, 3);
    (config.agent.actor, config.agent.critic) = (small, small);
    let t = &mut config.train;
    t.total_steps = steps;
    t.random_steps = 20;
    t.eval_every = steps;
    t.eval_episodes = 2;
    t.eval_envs = 2;
    t.checkpoint_every = 40;
    RunSpec {
        config,
        env: env.into(),
        env_options: Default::default(),
        seed: 1,
        out: out.to_path_buf(),
        device: Device::flex(),
        stop_after: None,
    }
}

#[test]
fn one_task_per_suite_trains_online_on_the_real_simulator() {
    for env in ["d4rl/hopper", "exorl/walker-run", "mt80/mw-reach"] {
        let dir = tempfile::tempdir().unwrap();
        let summary = run(&spec(env, 120, dir.path()), false, &mut |_| {}).unwrap();
        assert_eq!(summary.steps, 120, "{env}");
        let row = summary.last_eval.expect("an evaluation at the end");
        assert!(row.eval_return.is_finite(), "{env}: {row:?}");
        assert!(row.critic_loss.is_finite(), "{env}: {row:?}");
        // Meta-World reports success; the others have no success signal.
        assert_eq!(row.eval_success.is_nan(), env != "mt80/mw-reach", "{env}");
        assert!(checkpoint::latest(dir.path()).is_some(), "{env}");
    }
}

#[test]
fn parallel_evaluation_equals_one_environment() {
    let eval = |envs: usize| {
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec("debug/pendulum", 60, dir.path());
        s.config.train.eval_episodes = 3;
        s.config.train.eval_envs = envs;
        run(&s, false, &mut |_| {}).unwrap().last_eval.unwrap()
    };
    let (one, three) = (eval(1), eval(3));
    assert_eq!(one.eval_return, three.eval_return);
    assert_eq!(one.eval_return_std, three.eval_return_std);
}

#[test]
fn a_crashing_child_stops_the_run_and_keeps_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    // debug/crash dies at its 50th step: after the checkpoint of step 40.
    let err = run(&spec("debug/crash", 120, dir.path()), false, &mut |_| {}).unwrap_err();
    assert!(
        err.contains("stopped at step 49") && err.contains("debug/crash"),
        "{err}"
    );
    assert!(err.contains("deliberate crash"), "{err}");
    let failure = fs::read_to_string(dir.path().join("failure.txt")).unwrap();
    assert!(failure.contains("last good checkpoint"), "{failure}");
    let state = fs::read_to_string(checkpoint::dir(dir.path()).join("state.json")).unwrap();
    assert!(state.contains("\"step\": 40"), "{state}");
    // The checkpoint resumes (the new child starts a new episode and fails at its own
    // 50th step, 50 steps later).
    let err = run(&spec("debug/crash", 120, dir.path()), true, &mut |_| {}).unwrap_err();
    assert!(err.contains("stopped at step 89"), "{err}");
}
