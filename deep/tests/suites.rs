//! Every task of the three suites of Appendix A (d4rl, exorl, all 80 of mt80) through
//! the bridge on the real simulators: it starts with the registry's dimensions, resets,
//! steps with random actions inside the declared reward range, and a reset with the
//! same seed repeats the same start and the same first transitions, within one child and
//! across two; D4RL's Adroit episodes end at D4RL's lengths.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;
use std::thread;
use std::time::Instant;
use successrl_deep::env::bridge::{Bridge, BridgeOptions};
use successrl_deep::env::suites::{self, Task};
use successrl_deep::env::{Environment, Step};

/// Children started at once.
const PARALLEL: usize = 4;
const STEPS: usize = 5;

fn rollout(env: &mut Bridge, seed: u64) -> Result<(Vec<f32>, Vec<Step>), String> {
    let first = env.reset(seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dims = env.spec().action_dim;
    let steps = (0..STEPS)
        .map(|_| {
            let a: Vec<f32> = (0..dims).map(|_| rng.random_range(-1.0..1.0)).collect();
            env.step(&a)
        })
        .collect::<Result<_, _>>()?;
    Ok((first, steps))
}

fn check(task: &Task, options: &BridgeOptions) -> Result<(), String> {
    let name = task.env_name();
    let mut env = Bridge::start(task, options)?;
    let (first, steps) = rollout(&mut env, 7)?;
    if first.len() != task.obs_dim {
        return Err(format!("{name}: reset gave {} values", first.len()));
    }
    for (t, s) in steps.iter().enumerate() {
        if !(task.reward.lo..=task.reward.hi).contains(&s.reward) {
            return Err(format!(
                "{name}: step {t} reward {} outside the registry range [{}, {}]",
                s.reward, task.reward.lo, task.reward.hi
            ));
        }
        if s.terminated || s.truncated {
            return Err(format!("{name}: episode ended at step {t} of {STEPS}"));
        }
    }
    let (again, steps_again) = rollout(&mut env, 7)?;
    if again != first || steps_again != steps {
        return Err(format!("{name}: the same seed gave a different rollout"));
    }
    let (other, _) = rollout(&mut env, 8)?;
    if other == first {
        return Err(format!("{name}: seeds 7 and 8 start in the same state"));
    }
    Ok(())
}

#[test]
fn every_task_of_every_suite_starts_resets_and_steps() {
    let options = BridgeOptions::from_env().expect("the simulator venv (run `make setup`)");
    let tasks: Vec<Task> = suites::all()
        .into_iter()
        .filter(|t| t.suite != "debug")
        .collect();
    assert_eq!(tasks.len(), 88);
    let queue = Mutex::new(tasks.iter());
    let failures = Mutex::new(Vec::new());
    let started = Instant::now();
    thread::scope(|scope| {
        for _ in 0..PARALLEL {
            scope.spawn(|| {
                while let Some(task) = { queue.lock().unwrap().next() } {
                    if let Err(e) = check(task, &options) {
                        failures.lock().unwrap().push(e);
                    }
                }
            });
        }
    });
    eprintln!(
        "{} tasks in {:.1} s",
        tasks.len(),
        started.elapsed().as_secs_f64()
    );
    let failures = failures.into_inner().unwrap();
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// One task per simulator package: two fresh children given the same seed and actions
/// produce identical rollouts.
#[test]
fn seeded_rollouts_repeat_across_processes() {
    let options = BridgeOptions::from_env().expect("the simulator venv (run `make setup`)");
    for name in [
        "d4rl/pointmaze",
        "d4rl/pen",
        "exorl/quadruped-run",
        "mt80/reacher-three-hard",
        "mt80/mw-pick-place",
    ] {
        let (suite, task) = name.split_once('/').unwrap();
        let task = suites::find(suite, task).unwrap();
        let run = || rollout(&mut Bridge::start(&task, &options).unwrap(), 21).unwrap();
        assert_eq!(run(), run(), "{name}");
    }
}

/// D4RL's episode lengths (d4rl/hand_manipulation_suite/__init__.py: pen 100, hammer 200,
/// where gymnasium-robotics registers pen with 200): truncated at exactly that agent step,
/// never terminated, through the bridge on the real simulator.
#[test]
fn adroit_episodes_truncate_at_d4rls_lengths() {
    let options = BridgeOptions::from_env().expect("the simulator venv (run `make setup`)");
    for (name, steps) in [("pen", 100), ("hammer", 200)] {
        let task = suites::find("d4rl", name).unwrap();
        assert_eq!(task.episode_steps, steps, "{name}");
        let mut env = Bridge::start(&task, &options).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for episode in 0..2 {
            env.reset(episode).unwrap();
            for t in 1..=steps {
                let a: Vec<f32> = (0..task.action_dim)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                let s = env.step(&a).unwrap();
                assert!(!s.terminated, "{name}: terminated at step {t}");
                assert_eq!(s.truncated, t == steps, "{name}: step {t} of {steps}");
            }
        }
    }
}
