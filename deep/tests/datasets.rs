//! The dataset importers against files the real tools write: a Minari dataset made by
//! `minari.DataCollector`, ExORL episodes rolled out on dm_control (rewards relabelled
//! from the stored physics), and a TD-MPC2 chunk written by `torch.save` of a TensorDict
//! (`tests/data/tdmpc2/make_chunk.py`). Every transition is compared with what the
//! simulator served (or the fixture's formula) exactly, unless a tolerance is stated.

use std::path::{Path, PathBuf};
use successrl_deep::dataset::collect::{self, Layout, Policy, Trace};
use successrl_deep::dataset::import::{self, Format};
use successrl_deep::dataset::writer::partial;
use successrl_deep::dataset::{Dataset, StoredTransition};
use successrl_deep::env::suites;

fn collect(task: &str, layout: Layout, episodes: usize, out: &Path) -> Trace {
    let (suite, name) = task.split_once('/').unwrap();
    let req = collect::Request {
        task: suites::find(suite, name).unwrap(),
        policy: Policy::Random,
        layout,
        episodes,
        seed: 3,
        out: out.to_path_buf(),
    };
    let mut trace = Trace::default();
    let got = collect::run(&req, Some(&mut trace), &mut |_| {}).unwrap();
    assert_eq!(got.episodes, episodes);
    trace
}

fn import(
    format: Format,
    source: &Path,
    out: &Path,
    task: Option<&str>,
) -> Result<Dataset, String> {
    import_clipping(format, source, out, task, false)
}

/// `import` with `clip_rewards` (`--clip-rewards`).
fn import_clipping(
    format: Format,
    source: &Path,
    out: &Path,
    task: Option<&str>,
    clip_rewards: bool,
) -> Result<Dataset, String> {
    let req = import::Request {
        format,
        source: source.to_path_buf(),
        out: out.to_path_buf(),
        task: task.map(|t| {
            let (s, n) = t.split_once('/').unwrap();
            suites::find(s, n).unwrap()
        }),
        clip_rewards,
    };
    let mut last = None;
    import::run(&req, &mut |p| last = Some(p))?;
    let p = last.expect("progress was reported");
    assert_eq!(
        p.episodes, p.total,
        "the progress reached the announced total"
    );
    Dataset::open(out)
}

/// Every stored transition against the served episodes; `reward_tol` 0 means exact.
fn assert_matches(data: &Dataset, trace: &Trace, reward_tol: f64) {
    let (o, a) = (data.meta.obs_dim, data.meta.action_dim);
    let mut i = 0;
    for (e, ep) in trace.episodes.iter().enumerate() {
        let (obs, actions, rewards) = (&ep.observations, &ep.actions, &ep.rewards);
        for t in 0..rewards.len() {
            let StoredTransition {
                obs: so,
                action,
                reward,
                next_obs,
                terminated: term,
                truncated,
                episode,
                ..
            } = data.transition(i);
            assert_eq!(episode, e);
            assert_eq!(so, &obs[t * o..(t + 1) * o], "episode {e} step {t} obs");
            assert_eq!(next_obs, &obs[(t + 1) * o..(t + 2) * o], "next obs");
            assert_eq!(
                action,
                &actions[t * a..(t + 1) * a],
                "episode {e} step {t} action"
            );
            assert!(
                (reward - rewards[t]).abs() <= reward_tol,
                "episode {e} step {t}: reward {reward} vs served {}",
                rewards[t]
            );
            let last = t + 1 == rewards.len();
            assert_eq!(
                (term, truncated),
                (last && ep.terminated, last && !ep.terminated)
            );
            i += 1;
        }
    }
    assert_eq!(
        i, data.meta.transitions,
        "no transitions beyond the served ones"
    );
}

#[test]
fn minari_datacollector_datasets_import_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    // Pendulum: actions in [-2, 2] (scaled back to [-1, 1] at import); PointMaze: dict
    // observations flattened in the bridge's order, D4RL reference scores.
    for (task, episodes) in [("debug/pendulum", 3), ("d4rl/pointmaze", 1)] {
        let id = format!("test/{}/random-v0", task.replace('/', "-"));
        let root = tmp.path().join("minari");
        let trace = collect(
            task,
            Layout::Minari {
                dataset_id: id.clone(),
            },
            episodes,
            &root,
        );
        let out = tmp.path().join(task.replace('/', "-"));
        let data = import(Format::Minari, &root.join(&id), &out, Some(task)).unwrap();
        assert_matches(&data, &trace, 0.0);
        assert_eq!(data.meta.source.dataset_id.as_deref(), Some(id.as_str()));
        assert_eq!(data.meta.task.as_deref(), Some(task));
        let (suite, name) = task.split_once('/').unwrap();
        let refs = suites::find(suite, name).unwrap().ref_scores;
        assert_eq!(
            refs.map(|[lo, hi]| (lo, hi)),
            data.meta
                .source
                .ref_min_score
                .zip(data.meta.source.ref_max_score),
            "{task}: reference scores carried over"
        );
    }
}

#[test]
fn exorl_episodes_import_with_rewards_relabelled_by_the_simulator() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("datasets");
    let trace = collect(
        "exorl/walker-run",
        Layout::Exorl {
            algorithm: "random".into(),
        },
        2,
        &root,
    );
    let buffer = root.join("walker/random/buffer");
    let out = tmp.path().join("walker-run");
    let data = import(Format::Exorl, &buffer, &out, Some("exorl/walker-run")).unwrap();
    // Relabelling recomputes each reward from the stored physics state: the same
    // floating-point operations as the step, up to the state round trip.
    assert_matches(&data, &trace, 1e-9);
    assert_eq!(
        data.meta.source.relabelled_for.as_deref(),
        Some("exorl/walker-run")
    );

    // Relabelled for another task of the same domain: same transitions, other rewards.
    let walk = tmp.path().join("walker-walk");
    let other = import(Format::Exorl, &buffer, &walk, Some("mt80/walker-walk")).unwrap();
    assert_eq!(other.transition(5).obs, data.transition(5).obs);
    let differ = (0..data.meta.transitions)
        .filter(|&i| other.transition(i).reward != data.transition(i).reward)
        .count();
    // (Where a random walker lies on the ground both rewards are the same zero.)
    assert!(
        differ > data.meta.transitions / 10,
        "{differ} rewards differ"
    );

    // A task of another domain: the observation width disagrees, nothing is written.
    let bad = tmp.path().join("cheetah");
    let err = import(Format::Exorl, &buffer, &bad, Some("exorl/cheetah-run"))
        .err()
        .unwrap();
    assert!(err.contains("observation"), "{err}");
    assert!(!bad.exists() && !partial(&bad).exists());
    let err = import(Format::Exorl, &buffer, &bad, None).err().unwrap();
    assert!(err.contains("--task"), "{err}");
}

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/tdmpc2/chunk_0.pt")
}

/// The fixture's values (tests/data/tdmpc2/make_chunk.py).
fn obs_value(n: usize, t: usize, j: usize) -> f32 {
    (n * 1000 + t) as f32 + j as f32 / 64.0
}
fn action_value(n: usize, t: usize, k: usize) -> f32 {
    ((n + t + k) % 17) as f32 / 8.0 - 1.0
}
fn reward_value(n: usize, t: usize) -> f64 {
    (n as f32 + t as f32 / 128.0) as f64
}

/// The fixture's rewards `n + t/128` exceed the `[0, 2]` of rows 4 and 5's dm_control
/// tasks (walker-run-backwards, cup-catch: 200 transitions); rows 0–3 are inside their
/// tasks' ranges. Each episode is checked against its MT80 task's range by index.
#[test]
fn tdmpc2_chunks_import_with_the_t_plus_one_alignment() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("mt80");
    let tasks = import::mt80_by_index().unwrap();
    let err = import(Format::Tdmpc2, &fixture(), &out, None)
        .err()
        .unwrap();
    let backwards = &tasks[20];
    assert!(
        err.starts_with(&format!(
            "{}: row 4: key 'rewards': step 0 is 4.0078125, outside the range [{}, {}] of {}",
            fixture().display(),
            backwards.reward.lo,
            backwards.reward.hi,
            backwards.env_name()
        )) && err.contains("100 of the episode's 100 rewards")
            && err.contains("--clip-rewards"),
        "{err}"
    );
    assert!(!out.exists() && !partial(&out).exists());
    let data = import_clipping(Format::Tdmpc2, &fixture(), &out, None, true).unwrap();
    assert_eq!(data.meta.clipped_rewards, 200);
    assert_eq!(
        (data.meta.obs_dim, data.meta.action_dim, data.meta.tasks),
        (39, 6, 80)
    );
    assert_eq!(data.meta.transitions, data.meta.episodes * 100);
    for i in 0..data.meta.transitions {
        let tr = data.transition(i);
        let (n, t) = (tr.episode, i % 100);
        let task = &tasks[tr.task as usize];
        for j in 0..39 {
            let want = |t| {
                if j < task.obs_dim {
                    obs_value(n, t, j)
                } else {
                    0.0
                }
            };
            assert_eq!(tr.obs[j], want(t), "row {n} t {t} obs[{j}]");
            assert_eq!(tr.next_obs[j], want(t + 1), "row {n} t {t} next obs[{j}]");
        }
        for k in 0..6 {
            let want = if k < task.action_dim {
                action_value(n, t + 1, k)
            } else {
                0.0
            };
            assert_eq!(tr.action[k], want, "row {n} t {t}: action is action[t + 1]");
        }
        let range = task.reward;
        assert_eq!(
            tr.reward,
            reward_value(n, t + 1).clamp(range.lo, range.hi),
            "row {n} t {t}: reward[t + 1], clipped into the task's range"
        );
        assert_eq!(tr.reward == reward_value(n, t + 1), n < 4, "row {n} t {t}");
        assert_eq!((tr.terminated, tr.truncated), (false, t == 99));
    }
    // One task at its native widths, as a single-task run on MT80 data reads it.
    let walker = &tasks[0];
    let one = Dataset::open(&out)
        .unwrap()
        .select_task(0, walker.obs_dim, walker.action_dim)
        .unwrap();
    assert_eq!(one.widths(), (24, 6));
}
