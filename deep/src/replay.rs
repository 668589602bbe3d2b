//! Transition storage with `n`-step segment sampling: the online replay buffer (a ring)
//! and offline datasets (the same structure, filled once). Segments follow the layout of
//! [`crate::targets`]: they stop at a terminal state, at an episode's end (a truncation
//! bootstraps from the last next-observation) and at the newest stored transition.

use rand::Rng;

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
        assert!(self.len > 0, "sampling an empty buffer");
        let (o, a) = (self.obs_dim, self.action_dim);
        let mut b = Batch {
            rows,
            n,
            ..Batch::default()
        };
        for _ in 0..rows {
            let start = rng.random_range(0..self.len);
            b.obs
                .extend_from_slice(&self.obs[start * o..(start + 1) * o]);
            b.action
                .extend_from_slice(&self.action[start * a..(start + 1) * a]);
            b.task.push(self.task[start]);
            let mut i = start;
            for k in 0..n {
                b.rewards.push(self.reward[i]);
                b.mask.push(1.0);
                let last = k + 1 == n || self.episode_end[i] || i == self.newest();
                if last {
                    b.rewards.extend(std::iter::repeat_n(0.0, n - k - 1));
                    b.mask.extend(std::iter::repeat_n(0.0, n - k - 1));
                    b.terminal.push(if self.terminated[i] { 1.0 } else { 0.0 });
                    b.next_obs
                        .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
                    break;
                }
                i = (i + 1) % self.capacity;
            }
        }
        b
    }
}
