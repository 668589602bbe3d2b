//! Is the critic calibrated on real rollouts? Every rule's critic read in one unit, the
//! success probability `P̂(s⁺|s, a)` (Theorem 4.4 maps a value critic's `V̂` onto it,
//! Section 4.3), against the Monte Carlo success target of the same `(s_t, a_t)` from the
//! rest of its episode:
//!
//! `G_t = Σ_{k=t}^{T−1} (1−γ) γ^{k−t} p(r_k) + γ^{T−t} · tail`, `p(r) = (R₋+r)/(R₋+R₊)`,
//!
//! where `tail` is `R₋/(R₋+R₊)` if the episode terminated (a terminal state enters `s⁺`
//! with that probability, Definition 4.3; the train loop stops bootstrapping there) and the
//! critic's own `P̂(s⁺|s_T, a_T)` if a time limit truncated it (the train loop bootstraps
//! there). Each `G_t` is one draw of the success event of recursion (5) along the episode,
//! so it is unbiased for `P^π(s⁺|s_t, a_t)` of the policy that generated it, up to the
//! truncated tail's `γ^{T−t}`-weighted critic error, which every row reports. The estimate
//! needs no state snapshots, so it works on the simulator bridge, which cannot restore one.
//!
//! That tail hides part of a bias: a critic off by `b` everywhere has a tail off by `b`
//! too, so row `t` shows `b(1 − γ^{T−t})` (43% of `b` hidden on average over a 200-step
//! episode at γ = 0.99). [`summarise`] reports the offset that explains the rows,
//! `Σ (prediction − G) / Σ (1 − tail weight)`, which is `b` for a constant offset and
//! the plain mean where no target leans on the critic (terminated episodes).
//!
//! [`crate::run::trained::load`] reads a run's latest checkpoint (single-task or
//! multitask), [`calibrate`]
//! rolls the policy out and [`summarise`]s the rows: bias, RMSE, a reliability diagram
//! ([`reliability`]) and its expected calibration error.

use crate::agent::Agent;
use crate::env::{self, EnvOptions, Environment};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use successrl_tabular::reward_range::RewardRange;
use successrl_tabular::targets::psplus_target;

/// The two-sided 95% point of the standard normal, for the bins' intervals.
const Z_95: f64 = 1.959_963_984_540_054;

/// Which policy acts in the rollouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RolloutPolicy {
    /// The SAC-style critic is trained on targets with `a' ~ π(·|s')` drawn from the
    /// stochastic actor (entropy not bootstrapped, Appendix A.2): it estimates the
    /// stochastic policy's `P^π(s⁺|s, a)`, so only rollouts of that policy give Monte
    /// Carlo targets of the quantity it learns. The default.
    Stochastic,
    /// The deterministic evaluation actor `tanh μ(s)`: a different policy than the one the
    /// critic estimates (usually a better one), for comparison.
    Deterministic,
}

/// What to roll out.
#[derive(Clone, Debug)]
pub struct Options {
    /// Episodes per task.
    pub episodes: usize,
    /// A row at every `every`-th step (`t = 0, every, 2·every, …`).
    pub every: usize,
    pub policy: RolloutPolicy,
    /// Seeds the resets and the policy's noise.
    pub seed: u64,
    /// Equal-width bins of the reliability diagram over `[0, 1]`.
    pub bins: usize,
    /// Keep only the rows whose target leans on the critic's own tail by at most this
    /// weight (`γ^{T−t}`; 1 keeps all). Near a time limit the tail is most of the target,
    /// which then agrees with the prediction by construction.
    pub max_tail_weight: f64,
}

impl Options {
    pub fn check(&self) -> Result<(), String> {
        for (flag, v) in [
            ("--episodes", self.episodes),
            ("--every", self.every),
            ("--bins", self.bins),
        ] {
            if v == 0 {
                return Err(format!("{flag} must be at least 1"));
            }
        }
        let w = self.max_tail_weight;
        if !(w > 0.0 && w <= 1.0) {
            return Err(format!("--max-tail-weight {w}: must be in (0, 1]"));
        }
        Ok(())
    }
}

/// A task whose `steps`-step episodes give every step's target a tail weight
/// `γ^{T−t} ≥ γ^T` above `max_tail_weight` would keep no row and report no number:
/// refused, naming `flag`, `task` and the weight (early terminations aside, which no
/// limit can count on).
pub fn check_rows_kept(
    flag: &str,
    max_tail_weight: f64,
    task: &str,
    steps: usize,
    gamma: f64,
) -> Result<(), String> {
    let least = gamma.powi(steps.min(i32::MAX as usize) as i32);
    if least > max_tail_weight {
        return Err(format!(
            "{flag} {max_tail_weight}: {task}'s {steps}-step episodes give every step's \
             target at least γ^{steps} = {least:.3} from the critic's own tail, so its \
             calibration would keep no row; raise it (1 keeps every row, and the bias is \
             corrected for the tail)"
        ));
    }
    Ok(())
}

/// How an episode ended, for the tail of its Monte Carlo targets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ending {
    /// A terminal state: `P(s⁺|s_T) = R₋/(R₋+R₊)` exactly (Definition 4.3).
    Terminated,
    /// Cut by a time limit: the critic's own `P̂(s⁺|s_T, a_T)` stands in for the rest.
    Truncated { tail: f64 },
}

/// The Monte Carlo success target of one step and how much of it is the critic's own
/// tail.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct McTarget {
    pub target: f64,
    /// `γ^{T−t}` after a truncation, 0 after a termination (no critic in the target).
    pub tail_weight: f64,
}

/// `G_t` for every step of an episode with (bounded) `rewards` `r_0 … r_{T−1}`, built
/// backwards through Eq. (6), `G_t = (1−γ) p(r_t) + γ G_{t+1}` (the shared scalar rule),
/// with the last step's `G_{T−1}` from the ending (a terminal next state or the tail).
pub fn mc_targets(
    rewards: &[f64],
    ending: Ending,
    gamma: f64,
    range: RewardRange,
) -> Vec<McTarget> {
    let (terminal, mut next, mut weight) = match ending {
        Ending::Terminated => (true, range.terminal_success(), 0.0),
        Ending::Truncated { tail } => (false, tail, 1.0),
    };
    let mut out = vec![
        McTarget {
            target: 0.0,
            tail_weight: 0.0
        };
        rewards.len()
    ];
    for (t, &r) in rewards.iter().enumerate().rev() {
        let last = t + 1 == rewards.len();
        next = psplus_target(r, terminal && last, next, gamma, range);
        weight *= gamma;
        out[t] = McTarget {
            target: next,
            tail_weight: weight,
        };
    }
    out
}

/// One recorded step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// Index into [`Calibration::tasks`].
    pub task: u32,
    pub episode: usize,
    pub t: usize,
    /// The critic's `P̂(s⁺|s_t, a_t)`; a value critic's may leave `[0, 1]` (kept as is).
    pub prediction: f64,
    pub mc_target: f64,
    pub tail_weight: f64,
}

/// One rollout.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub task: u32,
    pub episode: usize,
    pub steps: usize,
    pub terminated: bool,
    /// The undiscounted return of the environment's own rewards.
    pub episode_return: f64,
    /// Rewards outside the task's range, clipped into it for the targets (as
    /// `train.clip_rewards` clips them for training).
    pub clipped_rewards: usize,
}

/// One bin of the reliability diagram. Predictions below 0 fall in the first bin and
/// above 1 in the last (their means are kept, not clipped: [`Summary::outside_unit`]
/// counts them).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Bin {
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
    /// `None` in an empty bin.
    pub mean_prediction: Option<f64>,
    pub mean_target: Option<f64>,
    /// 95% interval of the bin's mean target with episodes as clusters (the rows of one
    /// episode are correlated): mean ± 1.96 × the cluster-robust standard error of a
    /// ratio mean. `None` with fewer than two episodes in the bin.
    pub ci: Option<[f64; 2]>,
}

/// Pooled statistics of a set of rows (every row counts once).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub rows: usize,
    pub episodes: usize,
    /// The critic's offset, `Σ (prediction − mc_target) / Σ (1 − tail_weight)`: a critic
    /// off by `b` everywhere shows `b(1 − w)` on a row whose target takes weight `w` from
    /// its own tail, so this is `b`, the whole bias (> 0 over-estimates).
    pub bias: f64,
    /// Mean of `prediction − mc_target` (the part of the bias the rows show).
    pub raw_bias: f64,
    /// Root mean square of `prediction − mc_target`; it includes the Monte Carlo
    /// target's own noise, so even a perfect critic has RMSE > 0.
    pub rmse: f64,
    /// Expected calibration error `Σ_b (n_b/N) |mean prediction_b − mean target_b|`.
    pub ece: f64,
    pub mean_prediction: f64,
    pub mean_target: f64,
    /// Share of predictions outside `[0, 1]` (only value critics' can be).
    pub outside_unit: f64,
    /// Mean [`Row::tail_weight`]: the share of the targets that is the critic's own
    /// bootstrap at a truncation.
    pub mean_tail_weight: f64,
    pub mean_return: f64,
    pub terminated_episodes: usize,
    pub clipped_rewards: usize,
    pub bins: Vec<Bin>,
}

/// Everything one calibration measured.
#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    /// The run's environment (`suite/label` for a multitask run).
    pub env: String,
    pub rule: String,
    pub gamma: f64,
    /// The range of the critic's success construction (a multitask run's union).
    pub range: RewardRange,
    /// The checkpoint's training step.
    pub step: usize,
    pub policy: RolloutPolicy,
    pub every: usize,
    pub seed: u64,
    /// Environment names, indexed by [`Row::task`].
    pub tasks: Vec<String>,
    pub rows: Vec<Row>,
    pub episodes: Vec<EpisodeRecord>,
    pub overall: Summary,
    /// One per task, in [`Calibration::tasks`] order.
    pub per_task: Vec<Summary>,
}

/// A task to roll out (the agent's task index is its position in [`Loaded::tasks`]).
#[derive(Clone, Debug)]
pub struct TaskEnv {
    pub name: String,
    pub options: EnvOptions,
    /// The task's own action width (a multitask agent's actions are padded).
    pub action_dim: usize,
    /// The bounds the task's targets and predictions are read in: the critic's own
    /// construction (`None`, a single task), or the task's own bounds (every task of a
    /// multitask set: learned there where its rewards were mapped, else the prediction is
    /// carried there through `V` by Theorem 4.4, so every rule reads in the task's units).
    pub own: Option<Own>,
}

/// A task's own bounds and whether the critic learned in them.
#[derive(Clone, Copy, Debug)]
pub struct Own {
    pub range: RewardRange,
    /// The critic learned the task in its own bounds
    /// ([`crate::task_set::TaskSet::reward_map`]): its
    /// predictions are already there.
    pub learned: bool,
}

/// A run's trained agent and what it acts on (read from a run directory by
/// [`crate::run::trained::load`]).
pub struct Loaded {
    pub agent: Agent,
    pub env: String,
    pub step: usize,
    /// The agent's observation width (observations are zero-padded to it).
    pub obs_width: usize,
    /// In task-index order.
    pub tasks: Vec<TaskEnv>,
}

/// Rolls `options.episodes` episodes of every task of `loaded` and summarises them;
/// `progress(done, total)` after each episode.
pub fn calibrate(
    loaded: &Loaded,
    options: &Options,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Calibration, String> {
    let what = Rollouts {
        env: &loaded.env,
        step: loaded.step,
        obs_width: loaded.obs_width,
        tasks: &loaded.tasks,
    };
    calibrate_agent(&loaded.agent, &what, options, progress)
}

/// What a calibration rolls out, beside the agent.
pub struct Rollouts<'a> {
    pub env: &'a str,
    /// The agent's training step.
    pub step: usize,
    /// The agent's observation width (observations are zero-padded to it).
    pub obs_width: usize,
    /// In task-index order.
    pub tasks: &'a [TaskEnv],
}

/// [`calibrate`] of a live agent.
pub fn calibrate_agent(
    agent: &Agent,
    loaded: &Rollouts,
    options: &Options,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Calibration, String> {
    let never = || false;
    calibrate_until(agent, loaded, options, progress, &never)
        .map(|c| c.expect("a calibration that never stops ends"))
}

/// [`calibrate_agent`] that gives up (`None`) once `stop()` holds, checked at every
/// simulator step: the train loop's measurement over training, which a stop request
/// ends mid-episode.
pub(crate) fn calibrate_until(
    agent: &Agent,
    loaded: &Rollouts,
    options: &Options,
    progress: &mut dyn FnMut(usize, usize),
    stop: &dyn Fn() -> bool,
) -> Result<Option<Calibration>, String> {
    options.check()?;
    let total = options.episodes * loaded.tasks.len();
    let (mut rows, mut episodes) = (Vec::new(), Vec::new());
    for (k, task) in loaded.tasks.iter().enumerate() {
        let mut env = env::make_with(&task.name, &task.options)?;
        let (steps, gamma) = (env.spec().max_episode_steps, agent.head.ctx.gamma);
        let cut = options.max_tail_weight;
        check_rows_kept("--max-tail-weight", cut, &task.name, steps, gamma)?;
        for e in 0..options.episodes {
            let episode = rollout(
                agent,
                env.as_mut(),
                (k as u32, e),
                task,
                loaded,
                options,
                stop,
            )
            .map_err(|err| format!("{}: episode {e}: {err}", task.name))?;
            let Some((r, record)) = episode else {
                return Ok(None);
            };
            rows.extend(r);
            episodes.push(record);
            progress(episodes.len(), total);
        }
    }
    if rows.is_empty() {
        return Err(format!(
            "--max-tail-weight {}: no step's target leans that little on the critic's \
             tail (γ^(T−t)); raise it",
            options.max_tail_weight
        ));
    }
    let per_task = (0..loaded.tasks.len() as u32)
        .map(|k| {
            let rows: Vec<Row> = rows.iter().filter(|r| r.task == k).cloned().collect();
            let eps: Vec<EpisodeRecord> =
                episodes.iter().filter(|e| e.task == k).cloned().collect();
            summarise(&rows, &eps, options.bins)
        })
        .collect();
    let ctx = agent.head.ctx;
    Ok(Some(Calibration {
        env: loaded.env.to_string(),
        rule: agent.head.rule.name().to_string(),
        gamma: ctx.gamma,
        range: ctx.range,
        step: loaded.step,
        policy: options.policy,
        every: options.every,
        seed: options.seed,
        tasks: loaded.tasks.iter().map(|t| t.name.clone()).collect(),
        overall: summarise(&rows, &episodes, options.bins),
        per_task,
        rows,
        episodes,
    }))
}

/// The reset seed of episode `e` of task `task`: apart from training's and evaluation's
/// (which start from the run seed unmixed), so calibration starts from fresh states.
fn reset_seed(seed: u64, task: u32, e: usize) -> u64 {
    (seed ^ 0xca1b_0a7e).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ ((u64::from(task) << 32) | e as u64)
}

/// Episode `e` of task `k`; rows at `t ≡ 0 (mod every)`, predictions in one batch. `None`:
/// `stop()` held before it ended.
fn rollout(
    agent: &Agent,
    env: &mut dyn Environment,
    (k, e): (u32, usize),
    task: &TaskEnv,
    loaded: &Rollouts,
    options: &Options,
    stop: &dyn Fn() -> bool,
) -> Result<Option<(Vec<Row>, EpisodeRecord)>, String> {
    // Each episode its own noise stream: a result does not depend on which ran before.
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    rng.set_stream((u64::from(k) << 32) | e as u64);
    let width = loaded.obs_width;
    let pad = |mut obs: Vec<f32>| {
        obs.resize(width, 0.0);
        obs
    };
    let mut act = |obs: &[f32]| match options.policy {
        RolloutPolicy::Stochastic => agent.act(obs, k, &mut rng),
        RolloutPolicy::Deterministic => agent.act_deterministic(obs, k),
    };
    let spec = env.spec().clone();
    let mut obs = pad(env.reset(reset_seed(options.seed, k, e))?);
    let (mut inputs, mut actions, mut recorded) = (Vec::new(), Vec::new(), Vec::new());
    let (mut rewards, mut ret, mut clipped) = (Vec::new(), 0.0, 0);
    let terminated = loop {
        if stop() {
            return Ok(None);
        }
        let t = rewards.len();
        let action = act(&obs);
        if t.is_multiple_of(options.every) {
            inputs.extend_from_slice(&obs);
            actions.extend_from_slice(&action);
            recorded.push(t);
        }
        let s = env.step(&action[..task.action_dim])?;
        ret += s.reward;
        let r = s.reward.clamp(spec.reward_range.lo, spec.reward_range.hi);
        clipped += usize::from(r != s.reward);
        if !r.is_finite() {
            return Err(format!("step {t}: reward {} is not finite", s.reward));
        }
        rewards.push(r);
        obs = pad(s.obs);
        if s.terminated {
            break true;
        }
        // The spec's limit truncates too, should an environment not say so itself.
        if s.truncated || rewards.len() >= spec.max_episode_steps {
            break false;
        }
    };
    if !terminated {
        // `P̂(s⁺|s_T) ≈ P̂(s⁺|s_T, a_T)`, `a_T` from the same policy: the one-sample
        // estimate the targets bootstrap from (Appendix A.2).
        inputs.extend_from_slice(&obs);
        actions.extend_from_slice(&act(&obs));
    }
    let ctx = agent.head.ctx;
    let range = task.own.map_or(ctx.range, |o| o.range);
    let mut predictions = agent.critic_success(&inputs, &actions, k);
    if let Some(own) = task.own.filter(|o| !o.learned) {
        // The critic's `V = ((R₋+R₊)P − R₋)/(1−γ)` in the set's bounds, read in the
        // task's (Theorem 4.4 both ways).
        let v = |p: f64| ctx.range.success_to_value(p, ctx.gamma);
        predictions
            .iter_mut()
            .for_each(|p| *p = own.range.value_to_success(v(*p), ctx.gamma));
    }
    if let Some(i) = predictions.iter().position(|p| !p.is_finite()) {
        let at = recorded
            .get(i)
            .map_or("the last state".into(), |t| format!("step {t}"));
        return Err(format!(
            "{at}: the critic's prediction is {}",
            predictions[i]
        ));
    }
    let ending = match terminated {
        true => Ending::Terminated,
        false => Ending::Truncated {
            tail: predictions[recorded.len()],
        },
    };
    let targets = mc_targets(&rewards, ending, ctx.gamma, range);
    let rows = recorded
        .iter()
        .zip(&predictions)
        .map(|(&t, &prediction)| Row {
            task: k,
            episode: e,
            t,
            prediction,
            mc_target: targets[t].target,
            tail_weight: targets[t].tail_weight,
        })
        .filter(|row: &Row| row.tail_weight <= options.max_tail_weight)
        .collect();
    let record = EpisodeRecord {
        task: k,
        episode: e,
        steps: rewards.len(),
        terminated,
        episode_return: ret,
        clipped_rewards: clipped,
    };
    Ok(Some((rows, record)))
}

/// The measurement after an evaluation: `train.calibration_episodes` episodes per task of
/// the stochastic actor, every step recorded, seeded by the run seed and the evaluation.
pub fn over_training_options(t: &crate::config::TrainConfig, seed: u64, eval: usize) -> Options {
    Options {
        episodes: t.calibration_episodes,
        every: 1,
        policy: RolloutPolicy::Stochastic,
        seed: seed ^ (0x0c41_1b00 + eval as u64),
        bins: 10,
        max_tail_weight: t.calibration_max_tail_weight,
    }
}

/// Pooled statistics of `rows` (from `episodes`) with a `bins`-bin reliability diagram.
pub fn summarise(rows: &[Row], episodes: &[EpisodeRecord], bins: usize) -> Summary {
    let n = rows.len() as f64;
    let mean = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).sum::<f64>() / n;
    let bins = reliability(rows, bins);
    let ece = bins
        .iter()
        .filter_map(|b| Some(b.count as f64 / n * (b.mean_prediction? - b.mean_target?).abs()))
        .sum();
    let eps = episodes.len().max(1) as f64;
    let shown: f64 = rows.iter().map(|r| r.prediction - r.mc_target).sum();
    let seen: f64 = rows.iter().map(|r| 1.0 - r.tail_weight).sum();
    Summary {
        rows: rows.len(),
        episodes: episodes.len(),
        bias: shown / seen,
        raw_bias: mean(&|r| r.prediction - r.mc_target),
        rmse: mean(&|r| (r.prediction - r.mc_target).powi(2)).sqrt(),
        ece,
        mean_prediction: mean(&|r| r.prediction),
        mean_target: mean(&|r| r.mc_target),
        outside_unit: mean(&|r| f64::from(u8::from(!(0.0..=1.0).contains(&r.prediction)))),
        mean_tail_weight: mean(&|r| r.tail_weight),
        mean_return: episodes.iter().map(|e| e.episode_return).sum::<f64>() / eps,
        terminated_episodes: episodes.iter().filter(|e| e.terminated).count(),
        clipped_rewards: episodes.iter().map(|e| e.clipped_rewards).sum(),
        bins,
    }
}

/// `k` equal-width bins of the prediction over `[0, 1]` (the first and last also take
/// what lies below 0 and above 1): per bin the count, mean prediction, mean Monte Carlo
/// target and its 95% interval.
pub fn reliability(rows: &[Row], k: usize) -> Vec<Bin> {
    // Per bin, per episode (the clusters, in order so that sums repeat bit for bit).
    let mut cells: Vec<BTreeMap<(u32, usize), Cluster>> = vec![BTreeMap::new(); k];
    for r in rows {
        let b = ((r.prediction * k as f64).floor().max(0.0) as usize).min(k - 1);
        let c = cells[b].entry((r.task, r.episode)).or_default();
        c.rows += 1.0;
        c.predictions += r.prediction;
        c.targets += r.mc_target;
    }
    cells
        .iter()
        .enumerate()
        .map(|(b, clusters)| {
            let sum = |f: fn(&Cluster) -> f64| clusters.values().map(f).sum::<f64>();
            let count = sum(|c| c.rows);
            let (mean_prediction, mean_target) = match count > 0.0 {
                true => (
                    Some(sum(|c| c.predictions) / count),
                    Some(sum(|c| c.targets) / count),
                ),
                false => (None, None),
            };
            let g = clusters.len() as f64;
            let ci = mean_target.filter(|_| g >= 2.0).map(|m| {
                // Var(Σ t / Σ n) ≈ G/(G−1) Σ_e (t_e − m n_e)² / (Σ n)².
                let ss: f64 = clusters
                    .values()
                    .map(|c| (c.targets - m * c.rows).powi(2))
                    .sum();
                let se = (g / (g - 1.0) * ss).sqrt() / count;
                [m - Z_95 * se, m + Z_95 * se]
            });
            Bin {
                lo: b as f64 / k as f64,
                hi: (b + 1) as f64 / k as f64,
                count: count as usize,
                mean_prediction,
                mean_target,
                ci,
            }
        })
        .collect()
}

/// One episode's rows in one bin.
#[derive(Clone, Debug, Default)]
struct Cluster {
    rows: f64,
    predictions: f64,
    targets: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use rand::Rng;

    const EPS: f64 = 1e-12;

    fn row(task: u32, episode: usize, t: usize, prediction: f64, mc_target: f64) -> Row {
        Row {
            task,
            episode,
            t,
            prediction,
            mc_target,
            tail_weight: 0.0,
        }
    }

    /// Three steps, rewards 1, −2, 0 in `[−2, 2]` (`p = 3/4, 0, 1/2`), γ = 0.9, by hand:
    /// `G_2 = 0.1·½ + 0.9·tail`, `G_1 = 0.1·0 + 0.9·G_2`, `G_0 = 0.1·¾ + 0.9·G_1`.
    #[test]
    fn monte_carlo_targets_of_a_three_step_episode_by_hand() {
        let range = RewardRange::new(-2.0, 2.0).unwrap();
        let rewards = [1.0, -2.0, 0.0];
        let tail = 0.3;
        let g = mc_targets(&rewards, Ending::Truncated { tail }, 0.9, range);
        let g2 = 0.05 + 0.9 * tail;
        let g1 = 0.9 * g2;
        let g0 = 0.075 + 0.9 * g1;
        for (got, want) in g.iter().zip([g0, g1, g2]) {
            assert!((got.target - want).abs() < EPS, "{got:?} vs {want}");
        }
        let weights: Vec<f64> = g.iter().map(|m| m.tail_weight).collect();
        for (got, want) in weights.iter().zip([0.729, 0.81, 0.9]) {
            assert!((got - want).abs() < EPS, "{weights:?}");
        }
        // Terminated: the tail is the terminal state's R₋/(R₋+R₊) = ½, whatever the
        // critic says, and no critic weight is left in the target.
        let g = mc_targets(&rewards, Ending::Terminated, 0.9, range);
        let t2 = 0.05 + 0.9 * 0.5;
        let want = [0.075 + 0.81 * t2, 0.9 * t2, t2];
        for (got, want) in g.iter().zip(want) {
            assert!((got.target - want).abs() < EPS, "{got:?} vs {want}");
            assert_eq!(got.tail_weight, 0.0);
        }
    }

    /// With an asymmetric range the terminal tail is `R₋/(R₋+R₊)`, not ½, and rewards
    /// at the bounds give the bounds: the best episode ending truncated on a perfect
    /// critic is 1 at every step.
    #[test]
    fn tails_follow_definition_4_3_and_bounds_give_bounds() {
        let range = RewardRange::new(-1.0, 3.0).unwrap();
        let g = mc_targets(&[0.0], Ending::Terminated, 0.5, range);
        assert!((g[0].target - (0.5 * 0.25 + 0.5 * 0.25)).abs() < EPS);
        let g = mc_targets(&[3.0; 5], Ending::Truncated { tail: 1.0 }, 0.99, range);
        assert!(g.iter().all(|m| (m.target - 1.0).abs() < EPS), "{g:?}");
        let g = mc_targets(&[-1.0; 5], Ending::Truncated { tail: 0.0 }, 0.99, range);
        assert!(g.iter().all(|m| m.target.abs() < EPS), "{g:?}");
    }

    /// The same target the value rules would compute, mapped by Theorem 4.4: the
    /// discounted return of a terminated episode.
    #[test]
    fn a_terminated_target_is_the_affine_image_of_the_discounted_return() {
        let range = RewardRange::new(-1.5, 0.5).unwrap();
        let (gamma, rewards) = (0.95, [0.2, -1.0, 0.5, -0.3]);
        let g = mc_targets(&rewards, Ending::Terminated, gamma, range);
        for t in 0..rewards.len() {
            let ret: f64 = rewards[t..]
                .iter()
                .enumerate()
                .map(|(k, r)| gamma.powi(k as i32) * r)
                .sum();
            let want = range.value_to_success(ret, gamma);
            assert!((g[t].target - want).abs() < EPS, "t {t}");
        }
    }

    /// Given rows: bins, counts, means, ECE and bias by hand.
    #[test]
    fn bins_and_ece_of_given_rows() {
        let rows = [
            row(0, 0, 0, 0.1, 0.0),
            row(0, 0, 1, 0.3, 0.5),
            row(0, 1, 0, 0.2, 0.2),
            row(0, 1, 1, 0.9, 0.6),
            row(0, 1, 2, -0.2, 0.1), // below 0: the first bin
        ];
        let bins = reliability(&rows, 2);
        assert_eq!(bins.iter().map(|b| b.count).collect::<Vec<_>>(), [4, 1]);
        let first = &bins[0];
        assert!((first.mean_prediction.unwrap() - 0.1).abs() < EPS);
        assert!((first.mean_target.unwrap() - 0.2).abs() < EPS);
        assert!((bins[1].mean_target.unwrap() - 0.6).abs() < EPS);
        // One episode in the last bin: no interval.
        assert!(bins[1].ci.is_none());
        let [lo, hi] = first.ci.unwrap();
        // Episode sums in bin 0: (n 2, targets 0.5), (n 2, targets 0.3); m = 0.2:
        // residuals 0.1, −0.1, se = √(2 · 0.02)/4 = 0.05.
        assert!((hi - lo - 2.0 * Z_95 * 0.05).abs() < EPS, "{lo} {hi}");
        let s = summarise(&rows, &[], 2);
        assert!((s.ece - (0.8 * 0.1 + 0.2 * 0.3)).abs() < EPS, "{}", s.ece);
        assert!((s.bias - (0.1 - 0.2 + 0.0 + 0.3 - 0.3) / 5.0).abs() < EPS);
        assert!((s.outside_unit - 0.2).abs() < EPS);
        let rmse = ((0.01 + 0.04 + 0.0 + 0.09 + 0.09) / 5.0f64).sqrt();
        assert!((s.rmse - rmse).abs() < EPS);
        // An empty bin has no means.
        let bins = reliability(&rows, 10);
        assert_eq!(bins.iter().map(|b| b.count).sum::<usize>(), rows.len());
        assert!(bins[5].mean_prediction.is_none() && bins[5].count == 0);
        assert_eq!(bins[9].count, 1, "0.9 is the last bin's lower edge");
    }

    /// A critic off by a constant `b` from the true success probabilities reports `b` as
    /// its bias, though each row's target carries `b` in its truncated tail (the rows show
    /// only `b(1 − γ^{T−t})`): a deterministic 200-step episode at γ = 0.99, whose true
    /// `P(s_t)` are its Monte Carlo targets with the true tail.
    #[test]
    fn a_constant_offset_is_reported_whole() {
        let range = RewardRange::new(-16.3, 0.0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let rewards: Vec<f64> = (0..200).map(|_| -16.3 * rng.random::<f64>()).collect();
        let (gamma, true_tail) = (0.99, 0.62);
        let truth = mc_targets(
            &rewards,
            Ending::Truncated { tail: true_tail },
            gamma,
            range,
        );
        for b in [-0.25, -0.03, 0.0, 0.1] {
            let targets = mc_targets(
                &rewards,
                Ending::Truncated {
                    tail: true_tail + b,
                },
                gamma,
                range,
            );
            let rows: Vec<Row> = (0..200)
                .map(|t| Row {
                    tail_weight: targets[t].tail_weight,
                    ..row(0, 0, t, truth[t].target + b, targets[t].target)
                })
                .collect();
            let s = summarise(&rows, &[], 10);
            assert!((s.bias - b).abs() < 1e-12, "{b}: {}", s.bias);
            // What the rows show alone: b times the mean share outside the tail, 1 − 43%.
            let hidden = rows.iter().map(|r| r.tail_weight).sum::<f64>() / 200.0;
            assert!((s.raw_bias - b * (1.0 - hidden)).abs() < 1e-12);
            assert!((0.42..0.44).contains(&hidden), "{hidden}");
        }
    }

    /// A critic that predicts its own Monte Carlo targets is calibrated: bias and ECE are
    /// exactly 0, whatever the rows.
    #[test]
    fn predictions_equal_to_their_targets_have_no_bias_and_no_calibration_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for case in 0..50 {
            let rows: Vec<Row> = (0..rng.random_range(1..300))
                .map(|i| {
                    let p = rng.random::<f64>().powi(3);
                    row(rng.random_range(0..3), i / 17, i % 17, p, p)
                })
                .collect();
            let s = summarise(&rows, &[], rng.random_range(1..20));
            assert_eq!((s.bias, s.ece, s.rmse), (0.0, 0.0, 0.0), "case {case}");
            assert_eq!(s.mean_prediction, s.mean_target);
        }
    }

    /// The critic's success readout of every rule is the scalar rule's
    /// [`successrl_tabular::learners::rule::Rule::success`] of each member's raw outputs,
    /// averaged over the ensemble.
    #[test]
    fn critic_success_is_the_scalar_readout_averaged_over_the_ensemble() {
        use burn::module::Module;
        use burn::tensor::{Tensor, TensorData};
        let spec = env::describe("pendulum").unwrap();
        let device = Device::flex();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let rows = 6;
        let obs: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let actions: Vec<f32> = (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect();
        for rule in crate::agent::RULES {
            let mut cfg = crate::config::Config::preset("pendulum").unwrap();
            cfg.agent.rule = rule.parse().unwrap();
            cfg.agent.critics = 2;
            cfg.agent.bins = 11;
            cfg.agent.n_step = 1;
            cfg.agent.critic.width = 8;
            cfg.agent.matmul_precision = cfg.agent.matmul_precision.resolved("flex");
            let agent = Agent::new(&cfg.agent, &spec, &[1], &device, &mut rng).unwrap();
            let got = agent.critic_success(&obs, &actions, 0);
            let x = Tensor::<2>::from_data(TensorData::new(obs.clone(), [rows, 3]), &device);
            let a = Tensor::<2>::from_data(TensorData::new(actions.clone(), [rows, 1]), &device);
            let members: Vec<Vec<f64>> = agent
                .online
                .critic
                .valid()
                .forward(x, a)
                .into_iter()
                .map(|o| {
                    let v = o
                        .into_data()
                        .convert::<f32>()
                        .try_into_vec::<f32>()
                        .unwrap();
                    v.into_iter().map(f64::from).collect()
                })
                .collect();
            let k = agent.head.outputs();
            for (b, g) in got.iter().enumerate() {
                let want = members
                    .iter()
                    .map(|m| {
                        agent
                            .head
                            .rule
                            .success(&m[b * k..(b + 1) * k], agent.head.ctx)
                    })
                    .sum::<f64>()
                    / 2.0;
                assert!((g - want).abs() < 1e-5, "{rule} row {b}: {g} vs {want}");
            }
        }
    }

    /// A fresh agent's rollouts on the native pendulum: one row per recorded step, each
    /// target the estimator's on the episode, every success probability of a Ps⁺ critic
    /// in `[0, 1]`, and the same seed the same numbers.
    #[test]
    fn rollouts_record_every_kth_step_and_repeat_under_a_seed() {
        let mut cfg = crate::config::Config::preset("pendulum").unwrap();
        cfg.agent.actor.width = 8;
        cfg.agent.critic.width = 8;
        cfg.agent.matmul_precision = cfg.agent.matmul_precision.resolved("flex");
        let device = Device::flex();
        let spec = env::describe("pendulum").unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let agent = Agent::new(&cfg.agent, &spec, &[1], &device, &mut rng).unwrap();
        let loaded = Loaded {
            agent,
            env: "pendulum".into(),
            step: 0,
            obs_width: 3,
            tasks: vec![TaskEnv {
                name: "pendulum".into(),
                options: EnvOptions::default(),
                action_dim: 1,
                own: None,
            }],
        };
        let options = Options {
            episodes: 2,
            every: 7,
            policy: RolloutPolicy::Stochastic,
            seed: 3,
            bins: 5,
            max_tail_weight: 1.0,
        };
        let mut calls = 0;
        let c = calibrate(&loaded, &options, &mut |_, _| calls += 1).unwrap();
        assert_eq!(calls, 2);
        // 200-step episodes, rows at t = 0, 7, …, 196.
        assert_eq!(c.rows.len(), 2 * 29);
        assert!(c.episodes.iter().all(|e| e.steps == 200 && !e.terminated));
        let gamma = cfg.agent.gamma;
        for r in &c.rows {
            assert!((0.0..=1.0).contains(&r.prediction) && (0.0..=1.0).contains(&r.mc_target));
            assert!(
                (r.tail_weight - gamma.powi(200 - r.t as i32)).abs() < 1e-12,
                "{r:?}"
            );
        }
        assert_eq!(c.overall.bins.iter().map(|b| b.count).sum::<usize>(), 58);
        assert_eq!(c.per_task.len(), 1);
        assert_eq!(c.per_task[0], c.overall);
        let again = calibrate(&loaded, &options, &mut |_, _| ()).unwrap();
        assert_eq!(again.rows, c.rows);
        let other = Options { seed: 4, ..options };
        assert_ne!(
            calibrate(&loaded, &other, &mut |_, _| ()).unwrap().rows,
            c.rows
        );
        // Rows near the time limit, whose targets are mostly the critic's own tail, can be
        // left out: γ^(200−t) ≤ 0.2 keeps t ≤ 39 (t = 0, 7, …, 35 here).
        let early = Options {
            max_tail_weight: 0.2,
            ..options
        };
        let kept = calibrate(&loaded, &early, &mut |_, _| ()).unwrap();
        assert_eq!(kept.rows.len(), 2 * 6);
        assert!(kept.rows.iter().all(|r| r.tail_weight <= 0.2 && r.t <= 35));
        let none = Options {
            max_tail_weight: 1e-30,
            ..options
        };
        assert!(
            calibrate(&loaded, &none, &mut |_, _| ())
                .unwrap_err()
                .contains("raise it")
        );
    }
}
