//! Every seed a run derives from its own: episodes, evaluations and the tasks of a set each
//! draw from streams apart from the training generator, so evaluating (or adding a task)
//! never moves training's draws, and a result never depends on which simulator ran it.

/// The seed of episode `episode` of a run or collection seeded `seed` (distinct per seed).
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(episode)
}

/// The reset seed of episode `e` of evaluation `index` (`episodes` per evaluation); it
/// never touches the training generator.
pub fn eval_seed(seed: u64, index: usize, episodes: usize, e: usize) -> u64 {
    (seed ^ 0x5eed_e7a1).wrapping_mul(7919) + (index * episodes + e) as u64
}

/// The seed task `k` of a set of `tasks` draws its training episodes from: a set of one is
/// seeded as a single-task run, the tasks of a larger set apart from each other.
pub fn task_seed(seed: u64, k: usize, tasks: usize) -> u64 {
    match tasks {
        1 => seed,
        _ => seed ^ ((k as u64 + 1) << 40),
    }
}

/// The generator of evaluation `eval`'s task-gradient probe: apart from training's.
pub fn probe_seed(seed: u64, eval: usize) -> u64 {
    eval_seed(seed, eval, 1, 0) ^ 0x67_7261_6473
}
