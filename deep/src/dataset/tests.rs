use super::writer::{Episode, Writer, partial};
use super::*;
use crate::replay::{self, Replay, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use successrl_tabular::reward_range::RewardRange;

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

/// One episode per entry of `rewards` in Pendulum's widths (obs 3-d, actions 1-d).
fn write_rewards(dir: &Path, rewards: &[Vec<f64>], tasks: usize) -> Meta {
    let mut w = Writer::create(dir, 3, 1, tasks).unwrap();
    for (e, r) in rewards.iter().enumerate() {
        let t = r.len();
        let mut truncated = vec![false; t];
        truncated[t - 1] = true;
        w.episode(&Episode {
            observations: &vec![0.5; (t + 1) * 3],
            actions: &vec![0.0; t],
            rewards: r,
            terminated: &vec![false; t],
            truncated: &truncated,
            task: (e % tasks) as u32,
        })
        .unwrap();
    }
    w.finish(None, Provenance::default()).unwrap()
}

/// Overwrites stored reward `i` (a damaged file: the writer refuses non-finite ones).
fn damage_reward(dir: &Path, i: usize, value: f64) {
    let path = dir.join("rewards.f64");
    let mut bytes = fs::read(&path).unwrap();
    bytes[i * 8..(i + 1) * 8].copy_from_slice(&value.to_le_bytes());
    fs::write(&path, bytes).unwrap();
}

fn range(lo: f64, hi: f64) -> RewardRange {
    RewardRange::new(lo, hi).unwrap()
}

#[test]
fn rewards_are_checked_against_a_range_and_clipped_on_read() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    // Episode 1 step 2 is the first reward outside [-1, 1]; three in all.
    write_rewards(
        &dir,
        &[
            vec![0.0, 1.0, -1.0],
            vec![0.5, 0.5, 3.0, -0.25],
            vec![-2.0, 1.5],
        ],
        1,
    );
    let mut data = Dataset::open(&dir).unwrap();
    let check = data.check_rewards(|_| range(-1.0, 1.0));
    assert_eq!((check.checked, check.outside), (9, 3));
    let at = check.first_outside.unwrap();
    assert_eq!((at.episode, at.step, at.reward), (1, 2, 3.0));
    assert_eq!(check.non_finite, None);
    assert_eq!(data.check_rewards(|_| range(-2.0, 3.0)).outside, 0);

    // Unclipped, the sampled rewards hold the outside values; clipped, none is outside.
    let sampled = |d: &Dataset| replay::sample(d, 256, 1, &mut ChaCha8Rng::seed_from_u64(0));
    assert!(sampled(&data).rewards.contains(&3.0));
    assert_eq!(data.clip_rewards(|_| range(-1.0, 1.0)), 3);
    assert_eq!(data.clipped_rewards(), 3);
    let b = sampled(&data);
    assert!(b.rewards.iter().all(|r| (-1.0..=1.0).contains(r)), "{b:?}");
    assert!(b.rewards.contains(&1.0) && b.rewards.contains(&-1.0));
    assert_eq!(
        data.transition(5).reward,
        3.0,
        "the stored value is untouched"
    );

    // A single task's view checks only its own episodes (task 1: episode 1).
    let dir = tmp.path().join("two");
    write_rewards(&dir, &[vec![5.0], vec![0.0, 2.0]], 2);
    let one = Dataset::open(&dir).unwrap().select_task(1, 3, 1).unwrap();
    let check = one.check_rewards(|_| range(-1.0, 1.0));
    assert_eq!((check.checked, check.outside), (2, 1));
    assert_eq!(check.first_outside.unwrap().episode, 1);
    // Per-task ranges by index (MT80's, in `data inspect`).
    let all = Dataset::open(&dir).unwrap();
    let check = all.check_rewards(|t| {
        if t == 0 {
            range(0.0, 5.0)
        } else {
            range(0.0, 1.0)
        }
    });
    let at = check.first_outside.unwrap();
    assert_eq!((check.outside, at.episode, at.step, at.task), (1, 1, 1, 1));

    // A NaN (damage: the writer refuses them) is refused at load, naming file and row.
    damage_reward(&dir, 2, f64::NAN);
    let err = Dataset::open(&dir).err().unwrap();
    assert!(
        err.starts_with(&format!(
            "{}: row 2, episode 1 step 1: reward NaN",
            dir.join("rewards.f64").display()
        )),
        "{err}"
    );
}

#[test]
fn the_writer_refuses_rewards_outside_the_task_range_unless_clipping() {
    let tmp = tempfile::tempdir().unwrap();
    let rewards = [0.25, 4.0, -3.0, 1.0];
    let ep = |task| Episode {
        observations: &[0.0; 15],
        actions: &[0.0; 4],
        rewards: &rewards,
        terminated: &[false; 4],
        truncated: &[false; 4],
        task,
    };
    let bounds = vec![
        ("suite/a".to_string(), range(0.0, 1.0)),
        ("suite/b".to_string(), range(-5.0, 5.0)),
    ];
    let mut w = Writer::create(&tmp.path().join("strict"), 3, 1, 2).unwrap();
    w.bound_rewards(bounds.clone(), false).unwrap();
    w.episode(&ep(1)).unwrap();
    let err = w.episode(&ep(0)).unwrap_err();
    assert!(
        err.starts_with("key 'rewards': step 1 is 4, outside the range [0, 1] of suite/a")
            && err.contains("2 of the episode's 4 rewards")
            && err.contains("--clip-rewards"),
        "{err}"
    );
    let err = w.bound_rewards(bounds[..1].to_vec(), false).unwrap_err();
    assert!(err.contains("1 reward ranges for 2 task slots"), "{err}");

    let dir = tmp.path().join("clipped");
    let mut w = Writer::create(&dir, 3, 1, 2).unwrap();
    w.bound_rewards(bounds, true).unwrap();
    w.episode(&ep(0)).unwrap();
    w.episode(&ep(1)).unwrap();
    let meta = w.finish(None, Provenance::default()).unwrap();
    assert_eq!(meta.clipped_rewards, 2, "task a's two, none of task b's");
    let data = Dataset::open(&dir).unwrap();
    assert_eq!(data.meta.clipped_rewards, 2);
    let stored: Vec<f64> = (0..8).map(|i| data.transition(i).reward).collect();
    assert_eq!(stored, [0.25, 1.0, 0.0, 1.0, 0.25, 4.0, -3.0, 1.0]);
}

/// A datasets's `meta.json` alone, and older ones without `clipped_rewards`.
#[test]
fn read_meta_reads_only_meta_json() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    let meta = write_rewards(&dir, &[vec![0.0]], 1);
    fs::remove_file(dir.join("observations.f32")).unwrap();
    assert_eq!(read_meta(&dir).unwrap(), meta);
    let path = dir.join("meta.json");
    let text = fs::read_to_string(&path).unwrap();
    fs::write(&path, text.replace("\"clipped_rewards\": 0,", "")).unwrap();
    assert_eq!(read_meta(&dir).unwrap().clipped_rewards, 0);
    fs::write(&path, "{").unwrap();
    let err = read_meta(&dir).unwrap_err();
    assert!(err.starts_with(&format!("{}: ", path.display())), "{err}");
    let err = read_meta(&tmp.path().join("none")).unwrap_err();
    assert!(err.contains("not a dataset"), "{err}");
}

/// The run's task range at load (`train::run`, native Pendulum: `[−16.27…, 0]`): a reward
/// above it stops the run naming the episode and step; `train.clip_rewards` clips and
/// counts (run.json); a NaN reward stops it either way.
#[test]
fn a_run_checks_offline_rewards_against_the_task_range() {
    use crate::config::Config;
    use crate::nets::MlpShape;
    use crate::train::{RunSpec, run};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    let mut rewards = vec![vec![-1.0; 5], vec![-2.0; 6], vec![-0.5; 4]];
    rewards[1][3] = 0.5;
    rewards[2][0] = 2.0;
    rewards[2][2] = -20.0;
    write_rewards(&dir, &rewards, 1);
    let spec = |clip: bool, name: &str| {
        let mut config = Config::preset("pendulum").unwrap();
        config.agent.batch_size = 8;
        config.agent.actor = MlpShape::residual(8, 2);
        config.agent.critic = MlpShape::residual(8, 2);
        let t = &mut config.train;
        t.protocol = "offline".parse().unwrap();
        t.offline_data = Some(dir.display().to_string());
        t.clip_rewards = clip;
        (t.total_steps, t.eval_every, t.eval_episodes) = (4, 4, 1);
        t.checkpoint_every = 4;
        RunSpec {
            config,
            env: "pendulum".into(),
            env_options: Default::default(),
            seed: 0,
            out: tmp.path().join(name),
            device: burn::tensor::Device::flex(),
            stop_after: None,
        }
    };
    let err = run(&spec(false, "strict"), false, &mut |_| {}).unwrap_err();
    assert!(
        err.starts_with(&format!(
            "{}: episode 1 step 3: reward 0.5 is outside the range [{}, 0] of pendulum",
            dir.display(),
            -crate::env::pendulum::WORST_REWARD
        )) && err.contains("3 of its 15 rewards")
            && err.contains("set train.clip_rewards = true"),
        "{err}"
    );
    assert!(!err.contains('\n'), "one line: {err}");

    let out = tmp.path().join("clipped");
    run(&spec(true, "clipped"), false, &mut |_| {}).unwrap();
    let run_json: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run_json["offline_clipped_rewards"], 3);

    damage_reward(&dir, 7, f64::NAN);
    for clip in [false, true] {
        let err = run(&spec(clip, &format!("nan-{clip}")), false, &mut |_| {}).unwrap_err();
        assert!(
            err.contains("episode 1 step 2: reward NaN is not finite"),
            "clip {clip}: {err}"
        );
    }
}

/// A FIFO (or any non-regular file) in place of a dataset file is an error naming it, never
/// a read that waits for a writer.
#[test]
fn a_fifo_in_place_of_a_file_is_refused_without_blocking() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    write_rewards(&dir, &[vec![-1.0; 5]], 1);
    for name in ["rewards.f64", "meta.json"] {
        let path = dir.join(name);
        let kept = fs::read(&path).unwrap();
        fs::remove_file(&path).unwrap();
        let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path; mkfifo only creates the node.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let err = Dataset::open(&dir).err().expect("refused");
        assert!(
            err.contains(name) && err.contains("not a regular file"),
            "{err}"
        );
        fs::remove_file(&path).unwrap();
        fs::write(&path, kept).unwrap();
    }
    assert!(Dataset::open(&dir).is_ok());
}
