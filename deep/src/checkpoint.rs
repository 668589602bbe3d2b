//! Checkpoints: everything a run needs to continue bit-identically on CPU — parameters,
//! target critics, Adam moments, temperatures, the replay buffer, the generator state and
//! the environment's mid-episode state. A checkpoint is a directory written beside the
//! previous one and swapped in by renames, so a kill at any moment leaves a complete one.

use crate::params::NamedTensor;
use crate::replay::Replay;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

const TENSORS_MAGIC: &[u8; 8] = b"SRLTNS01";
const REPLAY_MAGIC: &[u8; 8] = b"SRLRPL01";

/// The generator's position: seed, stream and word position (ChaCha8).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RngState {
    pub seed: [u8; 32],
    pub stream: u64,
    /// The 128-bit word position as a decimal string (JSON numbers are f64).
    pub word_pos: String,
}

impl RngState {
    pub fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    pub fn restore(&self) -> Result<ChaCha8Rng, String> {
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|_| format!("rng.word_pos `{}` is not an integer", self.word_pos))?;
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// Writes named tensors: magic, count, then per tensor its path, shape and f32 values.
pub fn write_tensors(path: &Path, tensors: &[NamedTensor]) -> io::Result<()> {
    let mut w = BufWriter::new(fs::File::create(path)?);
    w.write_all(TENSORS_MAGIC)?;
    put_u64(&mut w, tensors.len() as u64)?;
    for t in tensors {
        put_u64(&mut w, t.path.len() as u64)?;
        w.write_all(t.path.as_bytes())?;
        put_u64(&mut w, t.shape.len() as u64)?;
        for &d in &t.shape {
            put_u64(&mut w, d as u64)?;
        }
        put_f32s(&mut w, &t.values)?;
    }
    w.flush()
}

/// Reads [`write_tensors`] output; errors name the file and what is wrong.
pub fn read_tensors(path: &Path) -> Result<Vec<NamedTensor>, String> {
    let err = |e: String| format!("{}: {e}", path.display());
    let mut r = open(path)?;
    magic(&mut r, TENSORS_MAGIC).map_err(err)?;
    let count = get_u64(&mut r).map_err(|e| err(e.to_string()))?;
    let mut out = Vec::new();
    for i in 0..count {
        let t = (|| -> io::Result<NamedTensor> {
            let len = get_u64(&mut r)? as usize;
            let mut name = vec![0; len];
            r.read_exact(&mut name)?;
            let rank = get_u64(&mut r)? as usize;
            let shape = (0..rank)
                .map(|_| get_u64(&mut r).map(|d| d as usize))
                .collect::<io::Result<Vec<_>>>()?;
            let values = get_f32s(&mut r)?;
            Ok(NamedTensor {
                path: String::from_utf8_lossy(&name).into_owned(),
                shape,
                values,
            })
        })()
        .map_err(|e| err(format!("tensor {i}: {e}")))?;
        if t.shape.iter().product::<usize>() != t.values.len() {
            return Err(err(format!(
                "tensor {} has shape {:?} but {} values",
                t.path,
                t.shape,
                t.values.len()
            )));
        }
        out.push(t);
    }
    Ok(out)
}

impl Replay {
    /// Writes the buffer (`checkpoint/replay.bin`; offline data has its own format,
    /// [`crate::dataset`]).
    pub fn save(&self, path: &Path) -> io::Result<()> {
        let mut w = BufWriter::new(fs::File::create(path)?);
        w.write_all(REPLAY_MAGIC)?;
        for v in [
            self.obs_dim,
            self.action_dim,
            self.capacity,
            self.head,
            self.len,
        ] {
            put_u64(&mut w, v as u64)?;
        }
        for column in [&self.obs, &self.action, &self.reward, &self.next_obs] {
            put_f32s(&mut w, column)?;
        }
        for flags in [&self.terminated, &self.episode_end] {
            let bytes: Vec<u8> = flags.iter().map(|&b| b as u8).collect();
            put_u64(&mut w, bytes.len() as u64)?;
            w.write_all(&bytes)?;
        }
        put_u64(&mut w, self.task.len() as u64)?;
        for &t in &self.task {
            w.write_all(&t.to_le_bytes())?;
        }
        w.flush()
    }

    /// Reads [`Replay::save`] output, checking every column's length.
    pub fn load(path: &Path) -> Result<Self, String> {
        let err = |e: String| format!("{}: {e}", path.display());
        let mut r = open(path)?;
        magic(&mut r, REPLAY_MAGIC).map_err(err)?;
        let io = |e: io::Error| err(format!("truncated or unreadable ({e})"));
        let mut dims = [0usize; 5];
        for d in &mut dims {
            *d = get_u64(&mut r).map_err(io)? as usize;
        }
        let [obs_dim, action_dim, capacity, head, len] = dims;
        let mut replay = Replay::new(obs_dim, action_dim, capacity);
        replay.head = head;
        replay.len = len;
        replay.obs = get_f32s(&mut r).map_err(io)?;
        replay.action = get_f32s(&mut r).map_err(io)?;
        replay.reward = get_f32s(&mut r).map_err(io)?;
        replay.next_obs = get_f32s(&mut r).map_err(io)?;
        for flags in [&mut replay.terminated, &mut replay.episode_end] {
            let n = get_u64(&mut r).map_err(io)? as usize;
            let mut bytes = vec![0; n];
            r.read_exact(&mut bytes).map_err(io)?;
            *flags = bytes.into_iter().map(|b| b != 0).collect();
        }
        let n = get_u64(&mut r).map_err(io)? as usize;
        replay.task = (0..n)
            .map(|_| {
                let mut b = [0; 4];
                r.read_exact(&mut b).map(|_| u32::from_le_bytes(b))
            })
            .collect::<io::Result<_>>()
            .map_err(io)?;
        let checks = [
            ("obs", replay.obs.len(), len * obs_dim),
            ("action", replay.action.len(), len * action_dim),
            ("reward", replay.reward.len(), len),
            ("next_obs", replay.next_obs.len(), len * obs_dim),
            ("terminated", replay.terminated.len(), len),
            ("episode_end", replay.episode_end.len(), len),
            ("task", replay.task.len(), len),
        ];
        for (column, got, want) in checks {
            if got != want {
                return Err(err(format!(
                    "column {column} has {got} values, expected {want}"
                )));
            }
        }
        if len > capacity || head >= capacity.max(1) {
            return Err(err(format!(
                "len {len}, head {head} and capacity {capacity} disagree"
            )));
        }
        if let Some(i) = replay.reward.iter().position(|r| !r.is_finite()) {
            return Err(err(format!("transition {i} has a non-finite reward")));
        }
        Ok(replay)
    }
}

/// The checkpoint directory of a run.
pub fn dir(out: &Path) -> PathBuf {
    out.join("checkpoint")
}

/// Writes a checkpoint with `write` into a fresh directory, then swaps it in.
pub fn save(out: &Path, write: impl FnOnce(&Path) -> io::Result<()>) -> io::Result<()> {
    let (tmp, old, current) = (
        out.join("checkpoint.tmp"),
        out.join("checkpoint.old"),
        dir(out),
    );
    if tmp.exists() {
        fs::remove_dir_all(&tmp)?;
    }
    fs::create_dir_all(&tmp)?;
    write(&tmp)?;
    if old.exists() {
        fs::remove_dir_all(&old)?;
    }
    if current.exists() {
        fs::rename(&current, &old)?;
    }
    fs::rename(&tmp, &current)?;
    if old.exists() {
        fs::remove_dir_all(&old)?;
    }
    Ok(())
}

/// The newest complete checkpoint of a run (the previous one if a swap was interrupted).
pub fn latest(out: &Path) -> Option<PathBuf> {
    [dir(out), out.join("checkpoint.old")]
        .into_iter()
        .find(|d| d.join("state.json").exists())
}

fn open(path: &Path) -> Result<BufReader<fs::File>, String> {
    fs::File::open(path)
        .map(BufReader::new)
        .map_err(|e| format!("{}: {e}", path.display()))
}

fn magic(r: &mut impl Read, want: &[u8; 8]) -> Result<(), String> {
    let mut got = [0; 8];
    r.read_exact(&mut got)
        .map_err(|e| format!("not a successrl file ({e})"))?;
    if &got != want {
        return Err(format!(
            "not a successrl {} file",
            String::from_utf8_lossy(&want[3..6])
        ));
    }
    Ok(())
}

fn put_u64(w: &mut impl Write, v: u64) -> io::Result<()> {
    w.write_all(&v.to_le_bytes())
}

fn get_u64(r: &mut impl Read) -> io::Result<u64> {
    let mut b = [0; 8];
    r.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}

fn put_f32s(w: &mut impl Write, v: &[f32]) -> io::Result<()> {
    put_u64(w, v.len() as u64)?;
    for x in v {
        w.write_all(&x.to_le_bytes())?;
    }
    Ok(())
}

fn get_f32s(r: &mut impl Read) -> io::Result<Vec<f32>> {
    let n = get_u64(r)? as usize;
    let mut bytes = vec![0; n * 4];
    r.read_exact(&mut bytes)?;
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}
