//! Synthetic multitask data in the layout of TD-MPC2's MT80 data as imported (one slot per
//! task of the suite, observations and actions zero-padded to the suite's widths,
//! 100-transition episodes as TD-MPC2's `[N, 101]` rows hold): for tests and for the
//! sampling benchmark, where no dataset hub is reachable. Values are uniform within each
//! task's native widths and reward range, zero beyond, so the data passes every check a
//! real import does.

use super::writer::{Episode, Writer};
use super::{Meta, Provenance};
use crate::env::suites::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Writes `episodes` episodes of `steps` transitions, task after task of `tasks` in turn,
/// into a dataset of `slots` task slots at widths `pad = (observation, action)`.
pub fn write(
    dir: &Path,
    tasks: &[Task],
    slots: usize,
    pad: (usize, usize),
    episodes: usize,
    steps: usize,
    seed: u64,
) -> Result<Meta, String> {
    if tasks.is_empty() || steps == 0 {
        return Err("a synthetic dataset needs at least one task and one step".into());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut w = Writer::create(dir, pad.0, pad.1, slots)?;
    let (mut obs, mut actions, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
    let mut truncated = vec![false; steps];
    truncated[steps - 1] = true;
    let terminated = vec![false; steps];
    for e in 0..episodes {
        let task = &tasks[e % tasks.len()];
        let row = |width: usize, native: usize, out: &mut Vec<f32>, rng: &mut ChaCha8Rng| {
            out.extend((0..width).map(|k| {
                if k < native {
                    rng.random_range(-1.0f32..1.0)
                } else {
                    0.0
                }
            }));
        };
        obs.clear();
        actions.clear();
        rewards.clear();
        for _ in 0..=steps {
            row(pad.0, task.obs_dim, &mut obs, &mut rng);
        }
        for _ in 0..steps {
            row(pad.1, task.action_dim, &mut actions, &mut rng);
            rewards.push(rng.random_range(task.reward.lo..=task.reward.hi));
        }
        w.episode(&Episode {
            observations: &obs,
            actions: &actions,
            rewards: &rewards,
            terminated: &terminated,
            truncated: &truncated,
            task: task.index as u32,
        })?;
    }
    let source = Provenance {
        format: "synthetic".into(),
        path: format!("successrl data synth (seed {seed})"),
        ..Provenance::default()
    };
    w.finish(None, source)
}
