//! The replay buffer's file (`checkpoint/replay.bin`): its dimensions, ring position and
//! columns in the [`crate::binfile`] layout; offline data has its own format,
//! [`crate::dataset`].

use super::Replay;
use crate::binfile::{Reader, put_f32s, put_u64};
use std::io::{self, Write};
use std::path::Path;

const REPLAY_MAGIC: &[u8; 8] = b"SRLRPL01";

impl Replay {
    /// Writes the buffer.
    pub fn write_to(&self, w: &mut impl Write) -> io::Result<()> {
        w.write_all(REPLAY_MAGIC)?;
        for v in [
            self.obs_dim,
            self.action_dim,
            self.capacity,
            self.head,
            self.len,
        ] {
            put_u64(w, v as u64)?;
        }
        for column in [&self.obs, &self.action, &self.reward, &self.next_obs] {
            put_f32s(w, column)?;
        }
        for flags in [&self.terminated, &self.episode_end] {
            let bytes: Vec<u8> = flags.iter().map(|&b| b as u8).collect();
            put_u64(w, bytes.len() as u64)?;
            w.write_all(&bytes)?;
        }
        put_u64(w, self.task.len() as u64)?;
        for &t in &self.task {
            w.write_all(&t.to_le_bytes())?;
        }
        Ok(())
    }

    /// Reads [`Replay::write_to`] output, checking every length and value.
    pub fn load(path: &Path) -> Result<Self, String> {
        let mut r = Reader::open(path, REPLAY_MAGIC)?;
        let mut dims = [0usize; 5];
        for (d, what) in dims
            .iter_mut()
            .zip(["obs_dim", "action_dim", "capacity", "head", "len"])
        {
            *d = r.u64(what)? as usize;
        }
        let [obs_dim, action_dim, capacity, head, len] = dims;
        if capacity == 0 || len > capacity || head >= capacity {
            return Err(r.err(format!(
                "len {len}, head {head} and capacity {capacity} disagree"
            )));
        }
        let mut replay = Replay::new(obs_dim, action_dim, capacity);
        replay.head = head;
        replay.len = len;
        replay.obs = r.f32s("column obs")?;
        replay.action = r.f32s("column action")?;
        replay.reward = r.f32s("column reward")?;
        replay.next_obs = r.f32s("column next_obs")?;
        for (flags, what) in [
            (&mut replay.terminated, "column terminated"),
            (&mut replay.episode_end, "column episode_end"),
        ] {
            let n = r.u64(what)?;
            *flags = r.bytes(n, what)?.into_iter().map(|b| b != 0).collect();
        }
        let n = r.u64("column task")?;
        let bytes = r.bytes(n.saturating_mul(4), "column task")?;
        replay.task = bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        r.end()?;
        let checks = [
            ("obs", replay.obs.len(), len.checked_mul(obs_dim)),
            ("action", replay.action.len(), len.checked_mul(action_dim)),
            ("reward", replay.reward.len(), Some(len)),
            ("next_obs", replay.next_obs.len(), len.checked_mul(obs_dim)),
            ("terminated", replay.terminated.len(), Some(len)),
            ("episode_end", replay.episode_end.len(), Some(len)),
            ("task", replay.task.len(), Some(len)),
        ];
        for (column, got, want) in checks {
            if Some(got) != want {
                return Err(r.err(format!(
                    "column {column} has {got} values, {len} transitions need {}",
                    want.map_or("more than memory holds".into(), |w| w.to_string())
                )));
            }
        }
        let columns = [
            ("reward", &replay.reward, 1),
            ("obs", &replay.obs, obs_dim),
            ("next_obs", &replay.next_obs, obs_dim),
            ("action", &replay.action, action_dim),
        ];
        for (column, values, width) in columns {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(r.err(format!(
                    "transition {} has a non-finite {column} ({})",
                    i / width.max(1),
                    values[i]
                )));
            }
        }
        Ok(replay)
    }
}
