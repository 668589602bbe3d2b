use super::writer::{Episode, Writer, partial};
use super::*;
use crate::replay::{self, Replay, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random episodes of 1–9 steps (obs 3-d, actions 2-d); every third one terminates.
struct Ep {
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    task: u32,
}

fn episodes(count: usize, tasks: u32, rng: &mut ChaCha8Rng) -> Vec<Ep> {
    (0..count)
        .map(|e| {
            let t = rng.random_range(1..10);
            let mut terminated = vec![false; t];
            let mut truncated = vec![false; t];
            if e % 3 == 0 {
                terminated[t - 1] = true;
            } else {
                truncated[t - 1] = true;
            }
            Ep {
                obs: (0..(t + 1) * 3).map(|_| rng.random()).collect(),
                actions: (0..t * 2).map(|_| rng.random_range(-1.0..1.0)).collect(),
                rewards: (0..t).map(|_| rng.random_range(-2.0..2.0)).collect(),
                terminated,
                truncated,
                task: rng.random_range(0..tasks),
            }
        })
        .collect()
}

fn view(ep: &Ep) -> Episode<'_> {
    Episode {
        observations: &ep.obs,
        actions: &ep.actions,
        rewards: &ep.rewards,
        terminated: &ep.terminated,
        truncated: &ep.truncated,
        task: ep.task,
    }
}

fn write(dir: &Path, eps: &[Ep], tasks: usize) -> Meta {
    let mut w = Writer::create(dir, 3, 2, tasks).unwrap();
    for ep in eps {
        w.episode(&view(ep)).unwrap();
    }
    w.finish(None, Provenance::default()).unwrap()
}

#[test]
fn every_transition_reads_back_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    let eps = episodes(20, 3, &mut ChaCha8Rng::seed_from_u64(1));
    let meta = write(&dir, &eps, 3);
    assert!(!partial(&dir).exists(), "the partial directory was renamed");
    let data = Dataset::open(&dir).unwrap();
    assert_eq!(data.meta, meta);
    let total: usize = eps.iter().map(|e| e.rewards.len()).sum();
    assert_eq!((meta.episodes, meta.transitions), (20, total));
    let mut i = 0;
    for (e, ep) in eps.iter().enumerate() {
        let t = ep.rewards.len();
        for s in 0..t {
            let got = data.transition(i);
            assert_eq!(got.obs, &ep.obs[s * 3..(s + 1) * 3], "transition {i}");
            assert_eq!(got.next_obs, &ep.obs[(s + 1) * 3..(s + 2) * 3]);
            assert_eq!(got.action, &ep.actions[s * 2..(s + 1) * 2]);
            assert_eq!(got.reward, ep.rewards[s]);
            assert_eq!((got.episode, got.task), (e, ep.task));
            let last = s + 1 == t;
            assert_eq!(got.terminated, last && ep.terminated[s]);
            assert_eq!(got.truncated, last && !ep.terminated[s]);
            i += 1;
        }
    }
    let sum = data.summary();
    assert_eq!(sum.per_task.iter().sum::<usize>(), total);
    assert_eq!(sum.terminations + sum.truncations, 20);
    let all: Vec<f64> = eps.iter().flat_map(|e| e.rewards.clone()).collect();
    assert_eq!(sum.reward_max, all.iter().copied().fold(f64::MIN, f64::max));
}

/// The dataset and a replay buffer holding the same transitions give the same batches
/// under the same generator: one segment rule for both.
#[test]
fn segments_match_the_replay_buffer() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    let eps = episodes(30, 2, &mut ChaCha8Rng::seed_from_u64(2));
    write(&dir, &eps, 2);
    let data = Dataset::open(&dir).unwrap();
    let mut buffer = Replay::new(3, 2, 10_000);
    for ep in &eps {
        let t = ep.rewards.len();
        for s in 0..t {
            buffer.push(Transition {
                obs: &ep.obs[s * 3..(s + 1) * 3],
                action: &ep.actions[s * 2..(s + 1) * 2],
                reward: ep.rewards[s] as f32,
                next_obs: &ep.obs[(s + 1) * 3..(s + 2) * 3],
                terminated: ep.terminated[s],
                episode_end: s + 1 == t,
                task: ep.task,
            });
        }
    }
    for n in [1, 3, 5] {
        let a = replay::sample(&data, 64, n, &mut ChaCha8Rng::seed_from_u64(n as u64));
        let b = buffer.sample(64, n, &mut ChaCha8Rng::seed_from_u64(n as u64));
        assert_eq!(a, b, "n = {n}");
    }
}

#[test]
fn a_task_is_selected_at_its_native_widths() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    let eps = episodes(40, 4, &mut ChaCha8Rng::seed_from_u64(3));
    write(&dir, &eps, 4);
    let one = Dataset::open(&dir).unwrap().select_task(2, 2, 1).unwrap();
    assert_eq!(one.widths(), (2, 1));
    let want: usize = eps
        .iter()
        .filter(|e| e.task == 2)
        .map(|e| e.rewards.len())
        .sum();
    assert_eq!(one.starts(), want);
    let b = replay::sample(&one, 200, 2, &mut ChaCha8Rng::seed_from_u64(0));
    assert_eq!((b.obs.len(), b.action.len()), (400, 200));
    assert!(
        b.task.iter().all(|&t| t == 0),
        "one task is task 0 of its agent"
    );
    // Every sampled observation is the first two columns of a task-2 observation.
    let task2: Vec<&[f32]> = eps
        .iter()
        .filter(|e| e.task == 2)
        .flat_map(|e| e.obs.chunks(3))
        .collect();
    for row in b.obs.chunks(2) {
        assert!(task2.iter().any(|o| o[..2] == *row), "{row:?}");
    }
    let err = Dataset::open(&dir)
        .unwrap()
        .select_task(9, 2, 1)
        .err()
        .unwrap();
    assert!(err.contains("no transitions of task 9"), "{err}");
    let err = Dataset::open(&dir)
        .unwrap()
        .select_task(1, 4, 1)
        .err()
        .unwrap();
    assert!(err.contains("task 1 needs 4"), "{err}");
}

#[test]
fn bad_episodes_are_refused_with_the_key_and_step() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    let mut w = Writer::create(&dir, 3, 2, 1).unwrap();
    let eps = episodes(3, 1, &mut ChaCha8Rng::seed_from_u64(4));
    let mut ep = eps.into_iter().find(|e| e.rewards.len() >= 3).unwrap();
    let t = ep.rewards.len();
    ep.rewards[1] = f64::NAN;
    let err = w.episode(&view(&ep)).unwrap_err();
    assert!(err.contains("'rewards': step 1 is NaN"), "{err}");
    ep.rewards[1] = 0.0;
    ep.obs[5] = f32::INFINITY;
    let err = w.episode(&view(&ep)).unwrap_err();
    assert!(
        err.contains("'observations': row 1 column 2 is inf"),
        "{err}"
    );
    ep.obs[5] = 0.0;
    ep.terminated[0] = true;
    let err = w.episode(&view(&ep)).unwrap_err();
    assert!(err.contains("'terminations' is set at step 0"), "{err}");
    ep.terminated[0] = false;
    ep.actions.pop();
    let err = w.episode(&view(&ep)).unwrap_err();
    assert!(
        err.contains(&format!(
            "'actions' has {} values, expected {}",
            2 * t - 1,
            2 * t
        )),
        "{err}"
    );
    ep.actions.push(1.5);
    w.episode(&view(&ep)).unwrap();
    w.finish(None, Provenance::default()).unwrap();
    let data = Dataset::open(&dir).unwrap();
    assert_eq!(
        data.meta.clipped_actions, 1,
        "the out-of-range action is counted"
    );
    assert_eq!(data.transition(t - 1).action[1], 1.0, "and clipped");

    let err = Writer::create(&dir, 3, 2, 1).err().unwrap();
    assert!(err.contains("already exists"), "{err}");
    let empty = tmp.path().join("empty");
    let err = Writer::create(&empty, 3, 2, 1)
        .unwrap()
        .finish(None, Provenance::default())
        .unwrap_err();
    assert!(err.contains("no episodes"), "{err}");
    assert!(!empty.exists() && !partial(&empty).exists());
}

#[test]
fn an_unfinished_or_damaged_dataset_does_not_open() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    {
        let mut w = Writer::create(&dir, 3, 2, 1).unwrap();
        let eps = episodes(2, 1, &mut ChaCha8Rng::seed_from_u64(5));
        w.episode(&view(&eps[0])).unwrap();
        // Dropped unfinished (an import that failed): nothing is left behind.
    }
    assert!(!dir.exists() && !partial(&dir).exists());
    let err = Dataset::open(&dir).err().unwrap();
    assert!(err.contains("not a dataset"), "{err}");

    // A killed import leaves only DIR.partial, which is named in the error.
    fs::create_dir_all(partial(&dir)).unwrap();
    let err = Dataset::open(&dir).err().unwrap();
    assert!(err.contains("did not finish"), "{err}");

    let eps = episodes(5, 1, &mut ChaCha8Rng::seed_from_u64(6));
    write(&dir, &eps, 1);
    let rewards = dir.join("rewards.f64");
    let bytes = fs::read(&rewards).unwrap();
    fs::write(&rewards, &bytes[..bytes.len() - 8]).unwrap();
    let err = Dataset::open(&dir).err().unwrap();
    assert!(
        err.contains("rewards.f64") && err.contains("truncated"),
        "{err}"
    );
}
