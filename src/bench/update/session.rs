//! The bench's agent and where its batches come from (synthetic transitions, or a dataset
//! as a training run draws it), updated as the training loop issues updates: each batch
//! drawn while the device runs the previous update.

use super::UpdateBench;
use crate::error::CliError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use successrl_deep::agent::{Agent, Pending};
use successrl_deep::backend::Device;
use successrl_deep::config::Config;
use successrl_deep::dataset::Dataset;
use successrl_deep::env::EnvSpec;
use successrl_deep::replay::{self, Batch, Replay, Transition};
use successrl_deep::task_set::TaskSet;
use successrl_tabular::reward_range::RewardRange;

/// What a session's agent is and where its batches come from: synthetic transitions of
/// --obs-dim and --action-dim, or --data.
pub(super) struct Feed {
    pub(super) spec: EnvSpec,
    /// Each task's action width (one task unless --data is multitask).
    action_dims: Vec<usize>,
    data: Option<Dataset>,
    serial: bool,
}

impl Feed {
    pub(super) fn of(args: &UpdateBench, config: &Config) -> Result<Self, CliError> {
        let spec_of = |obs_dim, action_dim| EnvSpec {
            name: "synthetic".into(),
            obs_dim,
            action_dim,
            reward_range: RewardRange::new(-1.0, 1.0).expect("a valid range"),
            max_episode_steps: 1000,
            reports_success: false,
        };
        let Some(path) = &args.data else {
            return Ok(Self {
                spec: spec_of(args.obs_dim, args.action_dim),
                action_dims: vec![args.action_dim],
                data: None,
                serial: args.serial,
            });
        };
        let data = Dataset::open(path).map_err(CliError)?;
        let (spec, action_dims, data) = match data.meta.tasks > 1 {
            true => {
                let set = TaskSet::parse(&args.suite, &args.tasks).map_err(CliError)?;
                let a = &config.agent;
                let spec = set
                    .posed_spec(a, TaskSet::bounds(a.task_bounds, a.rule))
                    .map_err(CliError)?;
                let data = set
                    .select(data)
                    .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
                (spec, set.action_dims(), data)
            }
            false => {
                let (o, a) = (data.meta.obs_dim, data.meta.action_dim);
                (spec_of(o, a), vec![a], data)
            }
        };
        Ok(Self {
            spec,
            action_dims,
            data: Some(data),
            serial: args.serial,
        })
    }
}

/// Which batches a session's updates get.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Source {
    /// Drawn before each update (from --data, or the synthetic transitions).
    Drawn,
    /// From --data, drawn before the timer and taken in turn: no sampling in the updates.
    Predrawn,
}

/// The transitions a session samples: --data, or synthetic ones.
enum Store<'a> {
    Data(&'a Dataset),
    Synthetic(Replay),
}

/// An agent (or a population) with the generators (one per seed) that drive its batches
/// and noise.
pub(super) struct Session<'a> {
    pub(super) agent: Agent,
    feed: &'a Feed,
    store: Store<'a>,
    predrawn: Vec<Vec<Batch>>,
    rngs: Vec<ChaCha8Rng>,
    /// The first seed's critic gradient norm (before clipping) of every update so far.
    pub(super) critic_norms: Vec<f64>,
}

impl<'a> Session<'a> {
    pub(super) fn new(
        config: &Config,
        feed: &'a Feed,
        source: Source,
        device: &Device,
        capture: bool,
        seeds: usize,
    ) -> Result<Self, CliError> {
        let mut a = config.agent.clone();
        a.capture_update = capture;
        let mut rngs: Vec<_> = (0..seeds as u64).map(ChaCha8Rng::seed_from_u64).collect();
        let agent = Agent::population(&a, &feed.spec, &feed.action_dims, device, &mut rngs)
            .map_err(CliError)?;
        let store = match &feed.data {
            Some(data) => Store::Data(data),
            None => Store::Synthetic(synthetic(&feed.spec, 4096, &mut rngs[0])),
        };
        let mut session = Self {
            agent,
            feed,
            store,
            predrawn: Vec::new(),
            rngs,
            critic_norms: Vec::new(),
        };
        if source == Source::Predrawn {
            session.predrawn = (0..4).map(|_| session.draw()).collect();
        }
        Ok(session)
    }

    /// A batch for every seed, each from its own generator.
    fn draw(&mut self) -> Vec<Batch> {
        let (rows, n) = (self.agent.config.batch_size, self.agent.config.n_step);
        let store = &self.store;
        self.rngs
            .iter_mut()
            .map(|rng| match store {
                Store::Data(data) => replay::sample(*data, rows, n, rng),
                Store::Synthetic(replay) => replay.sample(rows, n, rng),
            })
            .collect()
    }

    /// `warmup` untimed updates, then `repeats` runs of `updates` timed ones: (seconds of
    /// the first update, seconds of the whole warm-up, updates/s of each run).
    pub(super) fn timed(
        &mut self,
        warmup: usize,
        updates: usize,
        repeats: usize,
    ) -> Result<(f64, f64, Vec<f64>), CliError> {
        let cold = Instant::now();
        self.steps(warmup.min(1))?;
        let cold_s = cold.elapsed().as_secs_f64();
        self.steps(warmup.saturating_sub(1))?;
        let warmup_s = cold.elapsed().as_secs_f64();
        let mut rates = vec![];
        for _ in 0..repeats {
            let start = Instant::now();
            self.steps(updates)?;
            rates.push(updates as f64 / start.elapsed().as_secs_f64());
        }
        Ok((cold_s, warmup_s, rates))
    }

    /// `n` updates as the training loop issues them: each batch is drawn while the device
    /// runs the previous update, whose results are read just before the next launch
    /// (with --serial, after them); the last is read before returning.
    fn steps(&mut self, n: usize) -> Result<(), CliError> {
        let mut in_flight: Option<Pending> = None;
        for k in 0..n {
            if self.feed.serial
                && let Some(p) = in_flight.take()
            {
                self.finish(p)?;
            }
            let drawn = match self.predrawn.is_empty() {
                true => Some(self.draw()),
                false => None,
            };
            if let Some(p) = in_flight.take() {
                self.finish(p)?;
            }
            let batches = match &drawn {
                Some(b) => b,
                None => &self.predrawn[k % self.predrawn.len()],
            };
            in_flight = Some(self.agent.launch_population(batches, &mut self.rngs));
        }
        match in_flight {
            Some(p) => self.finish(p),
            None => Ok(()),
        }
    }

    fn finish(&mut self, pending: Pending) -> Result<(), CliError> {
        let stats = self.agent.finish(pending).map_err(CliError::new)?;
        self.critic_norms.push(stats[0].critic_grad_norm);
        Ok(())
    }
}

/// Uniform random transitions (no terminals): the update's cost does not depend on them.
fn synthetic(spec: &EnvSpec, n: usize, rng: &mut impl Rng) -> Replay {
    let mut replay = Replay::new(spec.obs_dim, spec.action_dim, n);
    let mut draw = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    for _ in 0..n {
        let (obs, action, next) = (
            draw(spec.obs_dim),
            draw(spec.action_dim),
            draw(spec.obs_dim),
        );
        let reward = draw(1)[0];
        replay.push(Transition {
            obs: &obs,
            action: &action,
            reward,
            next_obs: &next,
            terminated: false,
            episode_end: false,
            task: 0,
        });
    }
    replay
}
