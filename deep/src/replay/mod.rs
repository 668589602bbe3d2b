//! Transition storage with `n`-step segment sampling: the online replay buffer (a ring)
//! and, through [`Segments`], the offline datasets of [`crate::dataset`]. Segments follow the layout of
//! [`crate::targets`]: they stop at a terminal state, at an episode's end (a truncation
//! bootstraps from the last next-observation) and at the newest stored transition.

use rand::Rng;

mod file;

/// One stored transition.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: f32,
    pub next_obs: &'a [f32],
    pub terminated: bool,
    /// The episode ended here (terminated or truncated).
    pub episode_end: bool,
    pub task: u32,
}

/// A ring buffer of transitions, column by column.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub capacity: usize,
    /// Next write position.
    pub head: usize,
    pub len: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<bool>,
    pub episode_end: Vec<bool>,
    pub task: Vec<u32>,
}

/// A sampled batch in host memory, row-major, ready for tensors.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    pub rows: usize,
    pub n: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    /// `[rows, n]` segment rewards and their prefix mask.
    pub rewards: Vec<f32>,
    pub mask: Vec<f32>,
    /// 1 where the state after the segment is terminal.
    pub terminal: Vec<f32>,
    /// The observation after the segment (the bootstrap state).
    pub next_obs: Vec<f32>,
    pub task: Vec<u32>,
}

impl Batch {
    /// Rows of `self` followed by rows of `other` (RLPD's offline + online halves).
    pub fn concat(mut self, other: Batch) -> Batch {
        assert_eq!(self.n, other.n, "one n-step length per batch");
        self.rows += other.rows;
        self.obs.extend(other.obs);
        self.action.extend(other.action);
        self.rewards.extend(other.rewards);
        self.mask.extend(other.mask);
        self.terminal.extend(other.terminal);
        self.next_obs.extend(other.next_obs);
        self.task.extend(other.task);
        self
    }
}

impl Replay {
    pub fn new(obs_dim: usize, action_dim: usize, capacity: usize) -> Self {
        Self {
            obs_dim,
            action_dim,
            capacity,
            head: 0,
            len: 0,
            obs: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            episode_end: Vec::new(),
            task: Vec::new(),
        }
    }

    /// Appends a transition, overwriting the oldest once full.
    pub fn push(&mut self, t: Transition) {
        assert_eq!(t.obs.len(), self.obs_dim, "observation width");
        assert_eq!(t.action.len(), self.action_dim, "action width");
        let (o, a) = (self.obs_dim, self.action_dim);
        if self.len < self.capacity {
            self.obs.extend_from_slice(t.obs);
            self.action.extend_from_slice(t.action);
            self.reward.push(t.reward);
            self.next_obs.extend_from_slice(t.next_obs);
            self.terminated.push(t.terminated);
            self.episode_end.push(t.episode_end);
            self.task.push(t.task);
            self.len += 1;
        } else {
            let i = self.head;
            self.obs[i * o..(i + 1) * o].copy_from_slice(t.obs);
            self.action[i * a..(i + 1) * a].copy_from_slice(t.action);
            self.reward[i] = t.reward;
            self.next_obs[i * o..(i + 1) * o].copy_from_slice(t.next_obs);
            self.terminated[i] = t.terminated;
            self.episode_end[i] = t.episode_end;
            self.task[i] = t.task;
        }
        self.head = (self.head + 1) % self.capacity;
    }

    /// The index of the newest transition.
    fn newest(&self) -> usize {
        (self.head + self.capacity - 1) % self.capacity
    }

    /// `rows` uniformly drawn `n`-step segments.
    pub fn sample(&self, rows: usize, n: usize, rng: &mut impl Rng) -> Batch {
        sample(self, rows, n, rng)
    }
}

/// What `n`-step segment sampling needs of a store of transitions: the online ring
/// ([`Replay`]) and the memory-mapped offline datasets ([`crate::dataset::Dataset`]).
pub trait Segments {
    /// The number of transitions a segment may start at.
    fn starts(&self) -> usize;
    /// The transition of start `j` (`0 ≤ j < starts()`).
    fn start(&self, j: usize) -> usize;
    fn obs(&self, i: usize) -> &[f32];
    fn action(&self, i: usize) -> &[f32];
    fn reward(&self, i: usize) -> f32;
    fn next_obs(&self, i: usize) -> &[f32];
    fn terminated(&self, i: usize) -> bool;
    fn task(&self, i: usize) -> u32;
    /// The transition after `i` in the same episode, if it is stored.
    fn next_in_episode(&self, i: usize) -> Option<usize>;
}

/// `rows` segments with uniformly drawn starts.
pub fn sample(data: &impl Segments, rows: usize, n: usize, rng: &mut impl Rng) -> Batch {
    assert!(data.starts() > 0, "sampling an empty buffer");
    let starts = (0..rows).map(|_| data.start(rng.random_range(0..data.starts())));
    sample_at(data, starts, n)
}

/// The `n`-step segments starting at the transitions `starts`.
pub fn sample_at(
    data: &impl Segments,
    starts: impl ExactSizeIterator<Item = usize>,
    n: usize,
) -> Batch {
    let mut b = Batch {
        rows: starts.len(),
        n,
        ..Batch::default()
    };
    for start in starts {
        push_segment(data, &mut b, start);
    }
    b
}

/// Appends the `b.n`-step segment starting at transition `start` to `b`.
fn push_segment(data: &impl Segments, b: &mut Batch, start: usize) {
    let n = b.n;
    b.obs.extend_from_slice(data.obs(start));
    b.action.extend_from_slice(data.action(start));
    b.task.push(data.task(start));
    let mut i = start;
    for k in 0..n {
        b.rewards.push(data.reward(i));
        b.mask.push(1.0);
        match data.next_in_episode(i) {
            Some(next) if k + 1 < n => i = next,
            _ => {
                b.rewards.extend(std::iter::repeat_n(0.0, n - k - 1));
                b.mask.extend(std::iter::repeat_n(0.0, n - k - 1));
                b.terminal.push(if data.terminated(i) { 1.0 } else { 0.0 });
                b.next_obs.extend_from_slice(data.next_obs(i));
                return;
            }
        }
    }
}

impl Segments for Replay {
    fn starts(&self) -> usize {
        self.len
    }
    fn start(&self, j: usize) -> usize {
        j
    }
    fn obs(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }
    fn action(&self, i: usize) -> &[f32] {
        &self.action[i * self.action_dim..(i + 1) * self.action_dim]
    }
    fn reward(&self, i: usize) -> f32 {
        self.reward[i]
    }
    fn next_obs(&self, i: usize) -> &[f32] {
        &self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }
    fn terminated(&self, i: usize) -> bool {
        self.terminated[i]
    }
    fn task(&self, i: usize) -> u32 {
        self.task[i]
    }
    fn next_in_episode(&self, i: usize) -> Option<usize> {
        (!self.episode_end[i] && i != self.newest()).then(|| (i + 1) % self.capacity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Transitions `t = 0, 1, …` with reward `t`, observation `[t]`, next observation
    /// `[t + 0.5]`; `ends[t]` = (terminated, episode end).
    fn filled(capacity: usize, ends: &[(bool, bool)]) -> Replay {
        let mut r = Replay::new(1, 1, capacity);
        for (t, &(terminated, end)) in ends.iter().enumerate() {
            r.push(Transition {
                obs: &[t as f32],
                action: &[0.0],
                reward: t as f32,
                next_obs: &[t as f32 + 0.5],
                terminated,
                episode_end: end,
                task: 0,
            });
        }
        r
    }

    fn segment(r: &Replay, start: usize, n: usize) -> Batch {
        let mut b = Batch {
            rows: 1,
            n,
            ..Batch::default()
        };
        push_segment(r, &mut b, start);
        b
    }

    #[test]
    fn segments_stop_at_terminals_truncations_and_the_newest_transition() {
        let go = (false, false);
        // An episode truncated at t = 2, one terminated at t = 4, then t = 5, 6 running.
        let r = filled(10, &[go, go, (false, true), go, (true, true), go, go]);
        let b = segment(&r, 0, 4);
        assert_eq!(
            (b.rewards, b.mask),
            (vec![0.0, 1.0, 2.0, 0.0], vec![1.0, 1.0, 1.0, 0.0])
        );
        assert_eq!(
            (b.terminal, b.next_obs),
            (vec![0.0], vec![2.5]),
            "truncation bootstraps"
        );
        let b = segment(&r, 3, 4);
        assert_eq!(
            (b.rewards, b.terminal, b.next_obs),
            (vec![3.0, 4.0, 0.0, 0.0], vec![1.0], vec![4.5])
        );
        let b = segment(&r, 5, 4);
        assert_eq!(
            (b.rewards, b.mask),
            (vec![5.0, 6.0, 0.0, 0.0], vec![1.0, 1.0, 0.0, 0.0])
        );
        let b = segment(&r, 1, 1);
        assert_eq!((b.rewards, b.next_obs), (vec![1.0], vec![1.5]));
    }

    #[test]
    fn a_full_ring_overwrites_the_oldest_and_segments_wrap() {
        let go = (false, false);
        // Capacity 4, six pushes: slots hold t = 4, 5, 2, 3; the newest (t = 5) is slot 1.
        let r = filled(4, &[go; 6]);
        assert_eq!((r.len, r.head), (4, 2));
        assert_eq!(r.reward, vec![4.0, 5.0, 2.0, 3.0]);
        let b = segment(&r, 2, 3);
        assert_eq!(
            b.rewards,
            vec![2.0, 3.0, 4.0],
            "wraps from slot 3 to slot 0"
        );
        let b = segment(&r, 0, 3);
        assert_eq!(
            (b.rewards, b.mask),
            (vec![4.0, 5.0, 0.0], vec![1.0, 1.0, 0.0])
        );
        assert_eq!(b.next_obs, vec![5.5]);
    }
}
