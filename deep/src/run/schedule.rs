//! The protocol as a schedule of phases, each naming where its batches come from
//! (Appendix A.1): `online` is `[Online]`, `rlpd` `[Mixed(offline_ratio)]` (Ball et al.
//! 2023: half of every batch offline), `offline-online` `[Offline for offline_steps,
//! Mixed(offline_ratio)]` (ExORL's fine-tuning) and `offline` `[Offline]`. A phase that
//! draws online rows collects: every task's simulator takes a step per gradient step
//! (RLPD's ratio of one).

use crate::config::{Config, Protocol, TaskSampling};
use crate::dataset::Dataset;
use crate::replay::{self, Batch, Replay};
use rand::Rng;

/// Where one gradient step's batch comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Phase {
    /// The online replay only.
    Online,
    /// This share of the rows from the offline data, the rest online; a share of 0 is
    /// [`Phase::Online`] after an offline phase.
    Mixed(f64),
    /// The offline data only: no environment steps.
    Offline,
}

impl Phase {
    /// Whether the phase steps the environments.
    pub(crate) fn collects(self) -> bool {
        self != Phase::Offline
    }

    /// The metrics' `phase` column.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Phase::Offline => "offline",
            _ => "online",
        }
    }
}

/// The phases of `protocol` over a run.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Schedule {
    protocol: Protocol,
    offline_steps: usize,
    offline_ratio: f64,
}

impl Schedule {
    pub(crate) fn of(cfg: &Config) -> Self {
        Self {
            protocol: cfg.train.protocol,
            offline_steps: cfg.train.offline_steps,
            offline_ratio: cfg.train.offline_ratio,
        }
    }

    /// The phase of gradient step `step`.
    pub(crate) fn phase(&self, step: usize) -> Phase {
        match self.protocol {
            Protocol::Online => Phase::Online,
            Protocol::Rlpd => Phase::Mixed(self.offline_ratio),
            Protocol::OfflineOnline if step < self.offline_steps => Phase::Offline,
            Protocol::OfflineOnline => Phase::Mixed(self.offline_ratio),
            Protocol::Offline => Phase::Offline,
        }
    }

    /// Every phase the run goes through (in order).
    pub(crate) fn phases(&self) -> Vec<Phase> {
        match self.protocol {
            Protocol::OfflineOnline => vec![Phase::Offline, self.phase(self.offline_steps)],
            _ => vec![self.phase(0)],
        }
    }

    /// Whether any phase steps the environments.
    pub(crate) fn collects(&self) -> bool {
        self.phases().iter().any(|p| p.collects())
    }

    /// Whether any phase reads the offline data.
    pub(crate) fn reads_data(&self) -> bool {
        self.protocol != Protocol::Online
    }
}

/// The rows of a `rows`-row batch of `phase` that come from the online replays
/// ([`Sources::online_rows`]; `data`: whether the run has offline data).
pub(crate) fn online_rows(rows: usize, phase: Phase, data: bool) -> usize {
    match phase {
        Phase::Offline => 0,
        Phase::Mixed(r) if r > 0.0 && data => rows - (rows as f64 * r).round() as usize,
        _ => rows,
    }
}

/// What batches are drawn from: the offline data (of the whole set) and one online
/// replay per task.
pub(crate) struct Sources {
    pub(crate) data: Option<Dataset>,
    pub(crate) replays: Vec<Replay>,
    rows: usize,
    n: usize,
    random_steps: usize,
    sampling: TaskSampling,
    /// Tasks in the set.
    tasks: usize,
}

impl Sources {
    /// `replays`: one per task of a set of `tasks` where the run collects, else none.
    pub(crate) fn new(
        cfg: &Config,
        tasks: usize,
        data: Option<Dataset>,
        replays: Vec<Replay>,
    ) -> Self {
        Self {
            tasks,
            data,
            replays,
            rows: cfg.agent.batch_size,
            n: cfg.agent.n_step,
            random_steps: cfg.train.random_steps,
            sampling: cfg.train.task_sampling,
        }
    }

    /// The rows of a batch of `phase` drawn from the online replays: all of them, or
    /// with offline data the share `1 − r` of [`Phase::Mixed`] (RLPD's half; during
    /// `offline-online` fine-tuning `offline_ratio` says whether the offline data keeps
    /// being sampled). An offline batch has none.
    pub(crate) fn online_rows(&self, phase: Phase) -> usize {
        online_rows(self.rows, phase, self.data.is_some())
    }

    /// The transitions every task's replay must hold before `phase` updates: the random
    /// warm-up and at least the task's share of the batch's online rows (a smaller
    /// replay would repeat a handful of transitions across the batch, as the first
    /// online steps of `offline-online`, where `random_steps` is 0, would).
    fn need(&self, phase: Phase) -> usize {
        self.random_steps
            .max(self.online_rows(phase) / self.tasks)
            .max(1)
    }

    /// Whether this step updates: offline batches always; online ones once every task's
    /// replay holds [`Sources::need`].
    pub(crate) fn ready(&self, phase: Phase) -> bool {
        let need = self.need(phase);
        !phase.collects() || self.replays.iter().all(|r| r.len >= need)
    }

    /// The batch of a gradient step in `phase`: the offline rows first (uniform over the
    /// data's transitions, or with `train.task_sampling = "stratified"` a task of a
    /// multitask set, then one of its transitions), then the same number of online rows
    /// from every task's replay.
    pub(crate) fn batch(&self, phase: Phase, rng: &mut impl Rng) -> Batch {
        let online = self.online_rows(phase);
        let offline = match (&self.data, self.rows - online) {
            (Some(data), rows) if rows > 0 => Some(match self.sampling {
                TaskSampling::Stratified if self.tasks > 1 => {
                    data.sample_stratified(rows, self.n, rng)
                }
                _ => replay::sample(data, rows, self.n, rng),
            }),
            _ => None,
        };
        let online = (online > 0).then(|| {
            self.replays
                .iter()
                .map(|r| r.sample(online / self.tasks, self.n, rng))
                .reduce(Batch::concat)
                .expect("a set has tasks")
        });
        offline_first(offline, online)
    }

    /// A batch of `batch_size` rows of task `k` alone, in `phase`'s offline and online
    /// shares (the task-gradient probe).
    pub(crate) fn task_batch(&self, phase: Phase, k: usize, rng: &mut impl Rng) -> Batch {
        let online = self.online_rows(phase);
        let offline = match (&self.data, self.rows - online) {
            (Some(data), rows) if rows > 0 => Some(data.sample_task(k as u32, rows, self.n, rng)),
            _ => None,
        };
        let online = (online > 0).then(|| self.replays[k].sample(online, self.n, rng));
        offline_first(offline, online)
    }
}

/// A batch's offline rows, then its online rows (a phase draws one or both).
fn offline_first(offline: Option<Batch>, online: Option<Batch>) -> Batch {
    match (offline, online) {
        (Some(a), Some(b)) => a.concat(b),
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => unreachable!("a batch has rows"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::Transition;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn sources(cfg: &Config, data: Option<Dataset>, tasks: usize) -> Sources {
        let replays = (0..tasks).map(|_| Replay::new(1, 1, 2048)).collect();
        Sources::new(cfg, tasks, data, replays)
    }

    fn fill(s: &mut Sources, k: usize, n: usize) {
        for _ in 0..n {
            s.replays[k].push(Transition {
                obs: &[-1.0],
                action: &[0.0],
                reward: 0.0,
                next_obs: &[-1.0],
                terminated: false,
                episode_end: false,
                task: k as u32,
            });
        }
    }

    fn one_episode(dir: &std::path::Path) -> Dataset {
        use crate::dataset::writer::{Episode, Writer};
        let mut w = Writer::create(dir, 1, 1, 1).unwrap();
        w.episode(&Episode {
            observations: &[1.0; 6],
            actions: &[0.0; 5],
            rewards: &[0.0; 5],
            terminated: &[false; 5],
            truncated: &[false; 5],
            task: 0,
        })
        .unwrap();
        w.finish(None, Default::default()).unwrap();
        Dataset::open(dir).unwrap()
    }

    #[test]
    fn each_protocol_is_its_schedule_of_phases() {
        let mut c = Config::preset("exorl").unwrap();
        c.train.offline_steps = 10;
        c.train.offline_ratio = 0.25;
        let s = Schedule::of(&c);
        assert_eq!(c.train.protocol, Protocol::OfflineOnline);
        assert_eq!(s.phase(9), Phase::Offline);
        assert_eq!(s.phase(10), Phase::Mixed(0.25));
        assert_eq!(s.phases(), [Phase::Offline, Phase::Mixed(0.25)]);
        assert!(s.collects() && s.reads_data());
        c.train.protocol = Protocol::Rlpd;
        assert_eq!(Schedule::of(&c).phases(), [Phase::Mixed(0.25)]);
        c.train.protocol = Protocol::Offline;
        assert!(!Schedule::of(&c).collects());
        c.train.protocol = Protocol::Online;
        let s = Schedule::of(&c);
        assert_eq!(s.phases(), [Phase::Online]);
        assert!(s.collects() && !s.reads_data());
    }

    /// ExORL's fine-tuning starts with an empty online replay and no random warm-up: no
    /// update may draw a 1024-row batch from fewer transitions; RLPD needs its half.
    #[test]
    fn online_updates_wait_for_a_replay_that_holds_their_rows() {
        let tmp = tempfile::tempdir().unwrap();
        let exorl = Config::preset("exorl").unwrap();
        assert_eq!(exorl.train.random_steps, 0);
        let mut s = sources(&exorl, Some(one_episode(&tmp.path().join("d"))), 1);
        assert!(s.ready(Phase::Offline), "offline phase");
        fill(&mut s, 0, 1);
        assert!(!s.ready(Phase::Mixed(0.0)));
        fill(&mut s, 0, 1022);
        assert!(!s.ready(Phase::Mixed(0.0)));
        fill(&mut s, 0, 1);
        assert!(s.ready(Phase::Mixed(0.0)));
        assert_eq!(s.online_rows(Phase::Mixed(0.25)), 768);
        let mut rlpd = Config::preset("d4rl").unwrap();
        rlpd.train.random_steps = 0;
        let s = sources(&rlpd, Some(one_episode(&tmp.path().join("e"))), 1);
        assert_eq!(s.online_rows(Phase::Mixed(0.5)), 128);
        let no_data = sources(&rlpd, None, 1);
        assert_eq!(
            no_data.online_rows(Phase::Mixed(0.5)),
            256,
            "no offline data: all rows online"
        );
        // A set of two: each task's replay holds its half of the online rows.
        let mut two = sources(&rlpd, Some(one_episode(&tmp.path().join("f"))), 2);
        fill(&mut two, 0, 64);
        fill(&mut two, 1, 63);
        assert!(!two.ready(Phase::Mixed(0.5)));
        fill(&mut two, 1, 1);
        assert!(two.ready(Phase::Mixed(0.5)));
    }

    /// RLPD's batches: `offline_ratio` of the rows from the dataset (observations +1
    /// here), the rest from the online buffer (−1); offline rows first.
    #[test]
    fn rlpd_batches_mix_offline_and_online_rows_in_the_configured_ratio() {
        let tmp = tempfile::tempdir().unwrap();
        let mut cfg = Config::preset("pendulum").unwrap();
        cfg.agent.batch_size = 10;
        let mut s = sources(&cfg, Some(one_episode(&tmp.path().join("d"))), 1);
        fill(&mut s, 0, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (phase, offline_rows) in [
            (Phase::Mixed(0.5), 5),
            (Phase::Mixed(0.3), 3),
            (Phase::Mixed(0.0), 0),
            (Phase::Offline, 10),
        ] {
            let b = s.batch(phase, &mut rng);
            let want: Vec<f32> = (0..10)
                .map(|i| if i < offline_rows { 1.0 } else { -1.0 })
                .collect();
            assert_eq!(b.obs, want, "{phase:?}");
        }
    }
}
