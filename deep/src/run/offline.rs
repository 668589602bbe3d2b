//! A run's offline data (`train.offline_data`): the whole dataset of a single task, the
//! named task's transitions of multitask data (MT80) at its native widths, or a
//! multitask set's tasks at the set's padded widths; every reward checked against its
//! task's own range and served through the set's reward map.

use crate::dataset::Dataset;
use crate::env::suites;
use crate::task_set::TaskSet;
use std::path::Path;
use successrl_tabular::reward_range::RewardRange;

/// The offline data at `path` as the set trains on it; `maps[k]` carries task `k`'s
/// rewards into the agent's range ([`TaskSet::reward_map`]).
pub(crate) fn load(
    path: &Path,
    set: &TaskSet,
    maps: &[Option<(RewardRange, RewardRange)>],
    clip: bool,
) -> Result<Dataset, String> {
    let mut data = match set.is_single() {
        true => single(path, set, clip)?,
        false => multitask(path, set, clip)?,
    };
    if maps.iter().any(Option::is_some) {
        // Maps are per stored task slot; a terminal transition keeps Eq. (6)'s targets
        // only where the map keeps the terminal state's success probability.
        let mut slots = vec![None; data.meta.tasks.max(1)];
        let terminal = data.terminal_tasks();
        for (k, task) in set.tasks.iter().enumerate() {
            if let Some((own, shared)) = maps[k] {
                if (own.terminal_success() - shared.terminal_success()).abs() > 1e-12
                    && terminal[task.index]
                {
                    return Err(format!(
                        "{}: task {} has terminal transitions, and its bounds [{}, {}] give a \
                         terminal state another success probability than the set's [{}, {}] \
                         (agent.task_bounds = \"union\" poses every task in the set's)",
                        path.display(),
                        task.name,
                        own.lo,
                        own.hi,
                        shared.lo,
                        shared.hi
                    ));
                }
                slots[task.index] = Some((own, shared));
            }
        }
        data.map_rewards(slots);
    }
    Ok(data)
}

/// A single task's data: the whole dataset, or for multitask data (MT80) the named
/// task's transitions at its native widths.
fn single(path: &Path, set: &TaskSet, clip: bool) -> Result<Dataset, String> {
    let spec = set.spec(0);
    let mut data = Dataset::open(path)?;
    if let Some(task) = &data.meta.task
        && data.meta.tasks == 1
        && task != &spec.name
    {
        return Err(format!(
            "{}: the dataset was imported for {task}, this run is on {}",
            path.display(),
            spec.name
        ));
    }
    if data.meta.tasks > 1 {
        let task = match spec.name.split_once('/') {
            Some((suite, name)) => suites::find(suite, name)?,
            None => {
                return Err(format!(
                    "{}: multitask data, but {} is not a task of its suite",
                    path.display(),
                    spec.name
                ));
            }
        };
        data = data.select_task(task.index as u32, spec.obs_dim, spec.action_dim)?;
    }
    if data.widths() != (spec.obs_dim, spec.action_dim) {
        let (o, a) = data.widths();
        return Err(format!(
            "{}: transitions are {o}-d observations and {a}-d actions, env {} has {} and {}",
            path.display(),
            spec.name,
            spec.obs_dim,
            spec.action_dim
        ));
    }
    let task = (spec.reward_range, spec.name.clone());
    offline_rewards(&mut data, |_| task.clone(), clip)?;
    Ok(data)
}

/// A multitask set's data at the agent's padded widths, its rewards checked against each
/// task's own range (clipped into it with `clip`).
fn multitask(path: &Path, set: &TaskSet, clip: bool) -> Result<Dataset, String> {
    let agent_spec = set.agent_spec();
    let data = Dataset::open(path)?;
    let (o, a) = data.widths();
    if data.meta.tasks <= 1 {
        return Err(format!(
            "{}: single-task data; a multitask run needs a multitask import \
             (`successrl data import … --format tdmpc2`)",
            path.display()
        ));
    }
    if let Some(t) = set.tasks.iter().find(|t| t.index >= data.meta.tasks) {
        return Err(format!(
            "{}: {} task slots, task {} is index {}",
            path.display(),
            data.meta.tasks,
            t.env_name(),
            t.index
        ));
    }
    if let Some(t) = set.tasks.iter().find(|t| t.obs_dim > o || t.action_dim > a) {
        return Err(format!(
            "{}: observations {o}-d and actions {a}-d, narrower than task {} ({} and {})",
            path.display(),
            t.env_name(),
            t.obs_dim,
            t.action_dim
        ));
    }
    let mut data = set
        .select(data)?
        .narrow(agent_spec.obs_dim, agent_spec.action_dim)?;
    // Only the set's episodes are checked: each against its own task's range.
    let task_of = |i: u32| {
        let t = set.tasks.iter().find(|t| t.index == i as usize);
        t.map_or((set.agent_spec().reward_range, String::new()), |t| {
            (t.reward, t.env_name())
        })
    };
    offline_rewards(&mut data, task_of, clip)?;
    Ok(data)
}

/// Offline rewards must lie in their task's `[−R₋, R₊]` like online ones
/// ([`super::collect::bounded_reward`]): outside it the Ps⁺ target of Eq. (6) leaves
/// `[0, 1]`. A reward outside stops the run naming the episode and step, unless `clip`
/// (`train.clip_rewards`) clips them on read and counts them (`offline_clipped_rewards`
/// in run.json). NaN or infinite rewards (a damaged file) stop it either way.
/// `task_of(index)` gives the range and name of a task index of the data (one task for
/// single-task runs; each episode's own for multitask data).
fn offline_rewards(
    data: &mut Dataset,
    task_of: impl Fn(u32) -> (RewardRange, String),
    clip: bool,
) -> Result<(), String> {
    let range_of = |i: u32| task_of(i).0;
    let check = data.check_rewards(range_of);
    let dir = data.dir.display().to_string();
    if let Some(at) = check.non_finite {
        return Err(format!(
            "{dir}: episode {} step {}: reward {} is not finite (a damaged dataset; import it \
             again)",
            at.episode, at.step, at.reward
        ));
    }
    let Some(at) = check.first_outside else {
        return Ok(());
    };
    let name = task_of(at.task).1;
    if !clip {
        return Err(format!(
            "{dir}: episode {} step {}: reward {} is outside the range [{}, {}] of {name} ({} \
             of its {} rewards are; set train.clip_rewards = true to clip and count them)",
            at.episode, at.step, at.reward, at.range.lo, at.range.hi, check.outside, check.checked
        ));
    }
    let clipped = data.clip_rewards(range_of);
    eprintln!(
        "note: {dir}: {clipped} of {} offline rewards are outside their task's range (first: \
         [{}, {}] of {name}) and are clipped into it (train.clip_rewards; \
         offline_clipped_rewards in run.json)",
        check.checked, at.range.lo, at.range.hi
    );
    Ok(())
}
