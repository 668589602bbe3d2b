//! Offline datasets in one canonical on-disk format, memory-mapped so that a dataset far
//! larger than memory (TD-MPC2's 545 M MT80 transitions) is sampled without being loaded.
//!
//! A dataset is a directory, written by [`writer::Writer`] (into `DIR.partial`, renamed to
//! `DIR` only when complete) from the importers of [`import`] (Minari, ExORL, TD-MPC2):
//!
//! | file | contents (little-endian) |
//! |---|---|
//! | `meta.json` | [`Meta`]: widths, counts, provenance, reference scores |
//! | `observations.f32` | `[transitions + episodes, obs_dim]`: each episode's reset observation, then one row per step |
//! | `actions.f32` | `[transitions, action_dim]` in the agent's units `[−1, 1]` |
//! | `rewards.f64` | `[transitions]`, as the source stores them (clipped only by `--clip-rewards`) |
//! | `flags.u8` | `[transitions]`: bit 0 terminated, bit 1 truncated |
//! | `episodes.u64` | `[episodes + 1]`: the first transition of each episode, then `transitions` |
//! | `tasks.u32` | `[episodes]`: the task index of each episode (0 for single-task data) |
//!
//! `meta.json` also lists every other file's size and CRC-32 (`files`; absent in datasets
//! written before it). [`Dataset::open`] checks sizes, the episode index, that every
//! observation, action and reward is finite, and the checksums, and refuses an empty
//! dataset; each error names the file (and the row).
//!
//! Transition `i` of episode `e` goes from observation row `i + e` to row `i + e + 1`, so
//! observations are stored once (the `t`/`t + 1` alignment of every source is resolved at
//! import). The last transition of an episode ends it: a termination is terminal, anything
//! else bootstraps from the final observation (Section 3's treatment of time limits).
//!
//! Rewards must lie in the task's `[−R₋, R₊]` (Definition 4.3): outside it the Ps⁺ target
//! of Eq. (6), `(1−γ)(R₋ + r)/(R₋ + R₊) + γ P̄`, leaves `[0, 1]`. Imports that know the task
//! check them ([`writer::Writer::bound_rewards`]), and a run checks the rewards it samples
//! when it loads the data ([`Dataset::check_rewards`], [`Dataset::clip_rewards`]).

mod checks;
pub mod collect;
pub mod import;
pub mod synthetic;
pub mod writer;

use crate::durable::Manifest;
use crate::replay::{Batch, Segments};
use memmap2::Mmap;
use serde::{Deserialize, Serialize};
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use successrl_tabular::reward_range::RewardRange;

#[cfg(target_endian = "big")]
compile_error!("the dataset format is little-endian and memory-mapped as is");

/// The format tag in `meta.json`.
pub const FORMAT: &str = "successrl-dataset-1";

/// `meta.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    pub format: String,
    pub obs_dim: usize,
    pub action_dim: usize,
    pub episodes: usize,
    pub transitions: usize,
    /// Task slots of multitask data (80 for MT80); 1 otherwise.
    pub tasks: usize,
    /// Action values outside `[−1, 1]` in the source, clipped at import.
    pub clipped_actions: u64,
    /// Rewards outside their task's range in the source, clipped at import
    /// (`--clip-rewards`; absent in datasets written before the check).
    #[serde(default)]
    pub clipped_rewards: u64,
    /// The registry task (`suite/task`) the data was checked against at import, if any.
    pub task: Option<String>,
    pub source: Provenance,
    /// Size and CRC-32 of every other file of the dataset.
    #[serde(default)]
    pub files: Manifest,
}

/// Where a dataset came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `minari`, `exorl`, `tdmpc2`.
    pub format: String,
    pub path: String,
    pub dataset_id: Option<String>,
    /// The reference scores of normalised returns, `(R − min) / (max − min)`.
    pub ref_min_score: Option<f64>,
    pub ref_max_score: Option<f64>,
    /// The task whose reward function relabelled the data (ExORL).
    pub relabelled_for: Option<String>,
}

/// A memory-mapped dataset; [`Segments`] samples it like the replay buffer.
pub struct Dataset {
    pub meta: Meta,
    pub dir: PathBuf,
    observations: Mmap,
    actions: Mmap,
    rewards: Mmap,
    flags: Mmap,
    episodes: Mmap,
    tasks: Mmap,
    /// Widths served to the agent: the stored ones, or a single task's native ones.
    obs_width: usize,
    action_width: usize,
    /// The transitions segments may start at (`None`: all of them), and the task they
    /// belong to.
    selection: Option<Vec<u64>>,
    selected_task: Option<u32>,
    /// Served rewards are clipped into their episode's task range, one per task slot
    /// ([`Dataset::clip_rewards`]); the files are not touched.
    reward_clip: Option<Vec<RewardRange>>,
    clipped_rewards: u64,
    /// Served rewards are carried from their task's range into the agent's, one map per
    /// task slot ([`Dataset::map_rewards`]).
    reward_map: Option<Vec<Option<(RewardRange, RewardRange)>>>,
    /// A multitask view ([`Dataset::select_tasks`]).
    task_set: Option<TaskSet>,
}

/// The task set of a multitask view: where each stored task index sits in the set (the
/// agent's task index), and the set's episodes with their cumulative lengths, so a start
/// is found by binary search over episodes (memory per episode, not per transition).
struct TaskSet {
    position: Vec<Option<u32>>,
    episodes: Vec<u32>,
    /// `cum[k]`: transitions in `episodes[..k]` (`cum.len() = episodes.len() + 1`).
    cum: Vec<u64>,
    /// Per set position, the range of `episodes` holding its episodes (they are stored
    /// grouped by position for stratified draws).
    by_task: Vec<std::ops::Range<usize>>,
}

const TERMINATED: u8 = 1;
const TRUNCATED: u8 = 2;

impl Dataset {
    /// Opens a dataset directory, checking every file's size against `meta.json`, the
    /// episode index, that every value is finite, and the checksums.
    pub fn open(dir: &Path) -> Result<Self, String> {
        let meta = read_meta(dir)?;
        let meta_path = dir.join("meta.json");
        if meta.transitions == 0 || meta.episodes == 0 {
            return Err(format!(
                "{}: holds no transitions ({} episodes): an empty dataset",
                meta_path.display(),
                meta.episodes
            ));
        }
        if meta.obs_dim == 0 || meta.action_dim == 0 || meta.tasks == 0 {
            return Err(format!(
                "{}: obs_dim {}, action_dim {} and tasks {} must all be positive",
                meta_path.display(),
                meta.obs_dim,
                meta.action_dim,
                meta.tasks
            ));
        }
        let (n, e) = (meta.transitions, meta.episodes);
        // Sizes are products of header fields: a damaged header must not wrap around.
        let times = |a: usize, b: usize, what: &str| {
            a.checked_mul(b).ok_or_else(|| {
                format!("{}: {what}: {a} × {b} values overflow", meta_path.display())
            })
        };
        let rows = n
            .checked_add(e)
            .ok_or_else(|| format!("{}: transitions + episodes overflow", meta_path.display()))?;
        let obs_values = times(rows, meta.obs_dim, "observations")?;
        let action_values = times(n, meta.action_dim, "actions")?;
        let map = |name: &str, items: usize, size: usize| -> Result<Mmap, String> {
            let path = dir.join(name);
            regular_file(&path)?;
            let file = File::open(&path).map_err(|err| format!("{}: {err}", path.display()))?;
            let len = file
                .metadata()
                .map_err(|err| format!("{}: {err}", path.display()))?
                .len();
            let want = times(items, size, name)?;
            if len != want as u64 {
                return Err(format!(
                    "{}: {len} bytes, meta.json implies {items} values of {size} bytes \
                     (truncated or from another dataset?)",
                    path.display()
                ));
            }
            // SAFETY: the files are opened read-only and a finished dataset is never
            // rewritten in place (imports write a new directory and rename it).
            unsafe { Mmap::map(&file) }.map_err(|err| format!("{}: {err}", path.display()))
        };
        let data = Self {
            observations: map("observations.f32", obs_values, 4)?,
            actions: map("actions.f32", action_values, 4)?,
            rewards: map("rewards.f64", n, 8)?,
            flags: map("flags.u8", n, 1)?,
            episodes: map("episodes.u64", e + 1, 8)?,
            tasks: map("tasks.u32", e, 4)?,
            obs_width: meta.obs_dim,
            action_width: meta.action_dim,
            selection: None,
            selected_task: None,
            reward_clip: None,
            reward_map: None,
            clipped_rewards: 0,
            task_set: None,
            dir: dir.to_path_buf(),
            meta,
        };
        data.check_index()?;
        data.check_finite()?;
        data.check_sums()?;
        Ok(data)
    }

    fn episode_starts(&self) -> &[u64] {
        bytemuck::cast_slice(&self.episodes)
    }

    fn task_of(&self) -> &[u32] {
        bytemuck::cast_slice(&self.tasks)
    }

    fn rewards(&self) -> &[f64] {
        bytemuck::cast_slice(&self.rewards)
    }

    /// The episode holding transition `i`.
    fn episode(&self, i: usize) -> usize {
        self.episode_starts().partition_point(|&s| s <= i as u64) - 1
    }

    fn obs_row(&self, row: usize) -> &[f32] {
        let d = self.meta.obs_dim;
        let all: &[f32] = bytemuck::cast_slice(&self.observations);
        &all[row * d..row * d + self.obs_width]
    }

    /// The widths segments are served with.
    pub fn widths(&self) -> (usize, usize) {
        (self.obs_width, self.action_width)
    }

    /// The data of one task of a multitask dataset at its native widths (MT80 pads every
    /// task to the largest one's, Appendix A; the padding is dropped, not learned from).
    pub fn select_task(
        mut self,
        task: u32,
        obs_dim: usize,
        action_dim: usize,
    ) -> Result<Self, String> {
        if obs_dim > self.meta.obs_dim || action_dim > self.meta.action_dim {
            return Err(format!(
                "{}: holds {}-d observations and {}-d actions, task {task} needs {obs_dim} and \
                 {action_dim}",
                self.dir.display(),
                self.meta.obs_dim,
                self.meta.action_dim
            ));
        }
        let starts = self.episode_starts();
        let selection: Vec<u64> = self
            .task_of()
            .iter()
            .enumerate()
            .filter(|&(_, &t)| t == task)
            .flat_map(|(e, _)| starts[e]..starts[e + 1])
            .collect();
        if selection.is_empty() {
            return Err(format!(
                "{}: holds no transitions of task {task}",
                self.dir.display()
            ));
        }
        self.selection = Some(selection);
        self.selected_task = Some(task);
        self.obs_width = obs_dim;
        self.action_width = action_dim;
        Ok(self)
    }

    /// A multitask view of the tasks `set` (stored task indices, in the agent's order) at
    /// the stored, padded widths: segments start only in the set's episodes and carry their
    /// task's position in `set`. Every task of the set must have transitions.
    pub fn select_tasks(mut self, set: &[u32], names: &[String]) -> Result<Self, String> {
        let mut position = vec![None; self.meta.tasks];
        for (p, &t) in set.iter().enumerate() {
            let slot = position.get_mut(t as usize).ok_or_else(|| {
                format!(
                    "{}: task index {t} is beyond its {} task slots",
                    self.dir.display(),
                    self.meta.tasks
                )
            })?;
            *slot = Some(p as u32);
        }
        let starts = self.episode_starts();
        let mut grouped: Vec<Vec<u32>> = vec![Vec::new(); set.len()];
        for (e, &t) in self.task_of().iter().enumerate() {
            if let Some(p) = position[t as usize] {
                grouped[p as usize].push(e as u32);
            }
        }
        if let Some(p) = grouped.iter().position(Vec::is_empty) {
            return Err(format!(
                "{}: holds no transitions of task {} (task index {})",
                self.dir.display(),
                names.get(p).map_or("?", String::as_str),
                set[p]
            ));
        }
        let (mut episodes, mut cum, mut by_task) = (Vec::new(), vec![0u64], Vec::new());
        for group in grouped {
            let first = episodes.len();
            for e in group {
                let len = starts[e as usize + 1] - starts[e as usize];
                cum.push(cum.last().expect("starts at 0") + len);
                episodes.push(e);
            }
            by_task.push(first..episodes.len());
        }
        self.task_set = Some(TaskSet {
            position,
            episodes,
            cum,
            by_task,
        });
        Ok(self)
    }

    /// The view at narrower widths than stored (a task set whose widest observation or
    /// action is below the stored padding); the columns dropped are the padding.
    pub fn narrow(mut self, obs_dim: usize, action_dim: usize) -> Result<Self, String> {
        if obs_dim > self.meta.obs_dim || action_dim > self.meta.action_dim {
            return Err(format!(
                "{}: holds {}-d observations and {}-d actions, asked for {obs_dim} and {action_dim}",
                self.dir.display(),
                self.meta.obs_dim,
                self.meta.action_dim
            ));
        }
        self.obs_width = obs_dim;
        self.action_width = action_dim;
        Ok(self)
    }

    /// `rows` segments drawn stratified by task: a task of the set uniformly, then one of
    /// its transitions uniformly (`train.task_sampling = "stratified"`; uniform over all
    /// transitions, as TD-MPC2 samples, is [`crate::replay::sample`]).
    pub fn sample_stratified(&self, rows: usize, n: usize, rng: &mut impl rand::Rng) -> Batch {
        let set = self
            .task_set
            .as_ref()
            .expect("stratified sampling needs a task set (Dataset::select_tasks)");
        let starts = (0..rows).map(|_| {
            let range = set.by_task[rng.random_range(0..set.by_task.len())].clone();
            let (lo, hi) = (set.cum[range.start], set.cum[range.end]);
            self.start_at(set, rng.random_range(lo..hi))
        });
        crate::replay::sample_at(self, starts, n)
    }

    /// `rows` segments of task `k` of the set alone (its position in
    /// [`Dataset::select_tasks`]'s set), uniform over its transitions; a single-task view
    /// samples all of its own.
    pub fn sample_task(&self, k: u32, rows: usize, n: usize, rng: &mut impl rand::Rng) -> Batch {
        let Some(set) = self.task_set.as_ref() else {
            return crate::replay::sample(self, rows, n, rng);
        };
        let range = set.by_task[k as usize].clone();
        let (lo, hi) = (set.cum[range.start], set.cum[range.end]);
        let starts = (0..rows).map(|_| self.start_at(set, rng.random_range(lo..hi)));
        crate::replay::sample_at(self, starts, n)
    }

    /// Per stored task slot, whether any of its transitions is terminal.
    pub fn terminal_tasks(&self) -> Vec<bool> {
        let mut any = vec![false; self.meta.tasks.max(1)];
        let tasks = self.task_of();
        for (e, w) in self.episode_starts().windows(2).enumerate() {
            if (w[0]..w[1]).any(|i| self.flags[i as usize] & TERMINATED != 0) {
                any[tasks[e] as usize] = true;
            }
        }
        any
    }

    /// Serves each task slot's rewards through its map `(own, shared)`
    /// ([`RewardRange::map_into`], after any clip): the same map an online run applies
    /// before it stores a reward. The files are not touched.
    pub fn map_rewards(&mut self, maps: Vec<Option<(RewardRange, RewardRange)>>) {
        self.reward_map = maps.iter().any(Option::is_some).then_some(maps);
    }

    /// The transition that is the `k`-th of the set's episodes.
    fn start_at(&self, set: &TaskSet, k: u64) -> usize {
        let slot = set.cum.partition_point(|&c| c <= k) - 1;
        (self.episode_starts()[set.episodes[slot] as usize] + (k - set.cum[slot])) as usize
    }

    /// The rewards a run samples (the selected task's, or all) against the range of their
    /// episode's task index, `range_of(task)`.
    pub fn check_rewards(&self, range_of: impl Fn(u32) -> RewardRange) -> RewardCheck {
        let (rewards, tasks) = (self.rewards(), self.task_of());
        let mut check = RewardCheck::default();
        for (e, w) in self.episode_starts().windows(2).enumerate() {
            let task = tasks[e];
            if self.selected_task.is_some_and(|t| t != task) {
                continue;
            }
            if let Some(set) = &self.task_set
                && set.position[task as usize].is_none()
            {
                continue;
            }
            let range = range_of(task);
            for (step, &reward) in rewards[w[0] as usize..w[1] as usize].iter().enumerate() {
                let at = RewardAt {
                    episode: e,
                    step,
                    reward,
                    task,
                    range,
                };
                check.checked += 1;
                if !reward.is_finite() {
                    check.non_finite.get_or_insert(at);
                } else if !(range.lo..=range.hi).contains(&reward) {
                    check.outside += 1;
                    check.first_outside.get_or_insert(at);
                }
            }
        }
        check
    }

    /// Serves the sampled rewards clipped into their episode's task range
    /// `range_of(task index)` from now on (the files stay as they are: no copy of the
    /// reward column); returns and keeps how many of them lie outside it.
    pub fn clip_rewards(&mut self, range_of: impl Fn(u32) -> RewardRange) -> u64 {
        self.clipped_rewards = self.check_rewards(&range_of).outside;
        self.reward_clip = Some((0..self.meta.tasks as u32).map(range_of).collect());
        self.clipped_rewards
    }

    /// The sampled rewards that [`Dataset::clip_rewards`] clips (0 without clipping).
    pub fn clipped_rewards(&self) -> u64 {
        self.clipped_rewards
    }

    /// Counts, widths, reward statistics and episode lengths (`successrl data inspect`).
    pub fn summary(&self) -> Summary {
        let rewards = self.rewards();
        let flags: &[u8] = &self.flags;
        let lengths: Vec<u64> = self
            .episode_starts()
            .windows(2)
            .map(|w| w[1] - w[0])
            .collect();
        let mut per_task = vec![0usize; self.meta.tasks];
        for (e, &t) in self.task_of().iter().enumerate() {
            per_task[t as usize] += lengths[e] as usize;
        }
        Summary {
            reward_min: rewards.iter().copied().fold(f64::INFINITY, f64::min),
            reward_max: rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            reward_mean: rewards.iter().sum::<f64>() / rewards.len() as f64,
            terminations: flags.iter().filter(|&&f| f & TERMINATED != 0).count(),
            truncations: flags.iter().filter(|&&f| f & TRUNCATED != 0).count(),
            episode_min: lengths.iter().copied().min().unwrap_or(0) as usize,
            episode_max: lengths.iter().copied().max().unwrap_or(0) as usize,
            episode_mean: self.meta.transitions as f64 / self.meta.episodes as f64,
            per_task,
        }
    }

    /// Transition `i` in the stored widths, as the importer wrote it (tests, inspection;
    /// its reward is never clipped by [`Dataset::clip_rewards`]).
    pub fn transition(&self, i: usize) -> StoredTransition {
        let e = self.episode(i);
        let d = self.meta.obs_dim;
        let all: &[f32] = bytemuck::cast_slice(&self.observations);
        let a = self.meta.action_dim;
        let actions: &[f32] = bytemuck::cast_slice(&self.actions);
        StoredTransition {
            obs: all[(i + e) * d..(i + e + 1) * d].to_vec(),
            action: actions[i * a..(i + 1) * a].to_vec(),
            reward: self.rewards()[i],
            next_obs: all[(i + e + 1) * d..(i + e + 2) * d].to_vec(),
            terminated: self.flags[i] & TERMINATED != 0,
            truncated: self.flags[i] & TRUNCATED != 0,
            episode: e,
            task: self.task_of()[e],
        }
    }
}

/// Reads only a dataset's `meta.json` (the errors name the file), e.g. for its provenance
/// and reference scores without mapping the columns.
pub fn read_meta(dir: &Path) -> Result<Meta, String> {
    let meta_path = dir.join("meta.json");
    if !meta_path.exists() {
        let partial = writer::partial(dir).exists();
        return Err(format!(
            "{}: not a dataset (no meta.json){}; `successrl data import` makes one",
            dir.display(),
            if partial {
                " — an import into it did not finish"
            } else {
                ""
            }
        ));
    }
    regular_file(&meta_path)?;
    let text =
        fs::read_to_string(&meta_path).map_err(|e| format!("{}: {e}", meta_path.display()))?;
    let meta: Meta =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", meta_path.display()))?;
    if meta.format != FORMAT {
        return Err(format!(
            "{}: format `{}`, this build reads `{FORMAT}`",
            meta_path.display(),
            meta.format
        ));
    }
    Ok(meta)
}

/// A dataset's file must be a regular file: opening a FIFO blocks until a writer comes,
/// and a device or directory is not data. `metadata` follows symlinks without opening.
fn regular_file(path: &Path) -> Result<(), String> {
    match fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(format!(
            "{}: not a regular file (a FIFO, device or directory is never read as data)",
            path.display()
        )),
        Err(e) => Err(format!("{}: {e}", path.display())),
    }
}

/// What [`Dataset::check_rewards`] found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RewardCheck {
    /// Rewards checked.
    pub checked: u64,
    /// Finite rewards outside their task's range, and the first of them.
    pub outside: u64,
    pub first_outside: Option<RewardAt>,
    /// The first NaN or infinite reward (the writer refuses them: a damaged file).
    pub non_finite: Option<RewardAt>,
}

/// One reward of a dataset: episode, step within the episode, and its task's range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardAt {
    pub episode: usize,
    pub step: usize,
    pub reward: f64,
    pub task: u32,
    pub range: RewardRange,
}

/// One transition as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredTransition {
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: f64,
    pub next_obs: Vec<f32>,
    pub terminated: bool,
    pub truncated: bool,
    pub episode: usize,
    pub task: u32,
}

/// What [`Dataset::summary`] reports.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub reward_min: f64,
    pub reward_max: f64,
    pub reward_mean: f64,
    pub terminations: usize,
    pub truncations: usize,
    pub episode_min: usize,
    pub episode_max: usize,
    pub episode_mean: f64,
    /// Transitions per task slot.
    pub per_task: Vec<usize>,
}

impl Segments for Dataset {
    fn starts(&self) -> usize {
        if let Some(set) = &self.task_set {
            return *set.cum.last().expect("starts at 0") as usize;
        }
        self.selection
            .as_ref()
            .map_or(self.meta.transitions, Vec::len)
    }
    fn start(&self, j: usize) -> usize {
        if let Some(set) = &self.task_set {
            return self.start_at(set, j as u64);
        }
        self.selection.as_ref().map_or(j, |s| s[j] as usize)
    }
    fn obs(&self, i: usize) -> &[f32] {
        self.obs_row(i + self.episode(i))
    }
    fn action(&self, i: usize) -> &[f32] {
        let a = self.meta.action_dim;
        let all: &[f32] = bytemuck::cast_slice(&self.actions);
        &all[i * a..i * a + self.action_width]
    }
    fn reward(&self, i: usize) -> f32 {
        let r = self.rewards()[i];
        let slot = || self.task_of()[self.episode(i)] as usize;
        let r = match self.reward_clip.as_deref() {
            None => r,
            // Single-task data needs no lookup of the episode's task.
            Some([one]) => r.clamp(one.lo, one.hi),
            Some(slots) => {
                let range = &slots[slot()];
                r.clamp(range.lo, range.hi)
            }
        };
        match self.reward_map.as_deref().and_then(|maps| maps[slot()]) {
            Some((own, shared)) => own.map_into(&shared, r) as f32,
            None => r as f32,
        }
    }
    fn next_obs(&self, i: usize) -> &[f32] {
        self.obs_row(i + self.episode(i) + 1)
    }
    fn terminated(&self, i: usize) -> bool {
        self.flags[i] & TERMINATED != 0
    }
    fn task(&self, i: usize) -> u32 {
        if let Some(set) = &self.task_set {
            let stored = self.task_of()[self.episode(i)] as usize;
            return set.position[stored].expect("segments start in the set's episodes");
        }
        // Single-task views are task 0 of their agent.
        match self.selection {
            Some(_) => 0,
            None => self.task_of()[self.episode(i)],
        }
    }
    fn next_in_episode(&self, i: usize) -> Option<usize> {
        let end = self.episode_starts()[self.episode(i) + 1] as usize;
        (i + 1 < end).then_some(i + 1)
    }
}

#[cfg(test)]
mod tests;
