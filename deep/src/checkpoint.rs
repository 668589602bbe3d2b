//! Checkpoints: everything a run needs to continue bit-identically on CPU — parameters,
//! target critics, Adam moments, temperatures, the replay buffer, the generator state and
//! the environment's mid-episode state.
//!
//! A checkpoint is a directory: `tensors.bin`, `state.json`, the replays of a run that
//! collects (`replay.bin`, …) and `manifest.json` (each file's size and CRC-32, written
//! last). [`save`] writes it into
//! `checkpoint.tmp`, fsyncs it, and swaps it in by renames so that at every instant one
//! complete checkpoint is on disk, as `checkpoint` or, mid-swap, `checkpoint.old`; the
//! old one is removed only once the new one is in place. `checkpoint.tmp` never counts:
//! the one it would replace is still there. Every length field is checked against the
//! bytes left in the file before anything is allocated.

use crate::binfile::{Reader, put_f32s, put_u64};
use crate::durable::{self, FileWriter, Manifest, Site};
use crate::params::NamedTensor;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

const TENSORS_MAGIC: &[u8; 8] = b"SRLTNS01";

/// Every learned tensor ([`crate::agent::Agent::snapshot`]); every checkpoint has it.
pub const TENSORS: &str = "tensors.bin";
/// The training loop's state; every checkpoint has it.
pub const STATE: &str = "state.json";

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
        if pos >= 1 << 68 {
            // ChaCha8's word position is 68 bits (`set_word_pos` drops the rest).
            return Err(format!(
                "rng.word_pos {pos} is beyond the generator's 2^68 words"
            ));
        }
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// Writes named tensors: magic, count, then per tensor its path, shape and f32 values.
pub fn write_tensors(w: &mut impl Write, tensors: &[NamedTensor]) -> io::Result<()> {
    w.write_all(TENSORS_MAGIC)?;
    put_u64(w, tensors.len() as u64)?;
    for t in tensors {
        put_u64(w, t.path.len() as u64)?;
        w.write_all(t.path.as_bytes())?;
        put_u64(w, t.shape.len() as u64)?;
        for &d in &t.shape {
            put_u64(w, d as u64)?;
        }
        put_f32s(w, &t.values)?;
    }
    Ok(())
}

/// Reads [`write_tensors`] output; errors name the file and what is wrong. Every value
/// must be finite: a damaged weight or Adam moment is refused here, not found later as a
/// non-finite loss.
pub fn read_tensors(path: &Path) -> Result<Vec<NamedTensor>, String> {
    let mut r = Reader::open(path, TENSORS_MAGIC)?;
    let count = r.u64("tensor count")?;
    // Each tensor takes at least its three length fields.
    r.fits(count, 24, "tensor count")?;
    let mut out = Vec::new();
    for i in 0..count {
        let what = format!("tensor {i}");
        let len = r.u64(&what)?;
        let name = String::from_utf8_lossy(&r.bytes(len, &what)?).into_owned();
        let what = format!("tensor {name}");
        let rank = r.u64(&what)?;
        r.fits(rank, 8, &what)?;
        let shape = (0..rank)
            .map(|_| r.u64(&what).map(|d| d as usize))
            .collect::<Result<Vec<_>, _>>()?;
        let values = r.f32s(&what)?;
        let size = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if size != Some(values.len()) {
            return Err(r.err(format!(
                "tensor {name} has shape {shape:?} but {} values",
                values.len()
            )));
        }
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            return Err(r.err(format!(
                "tensor {name} holds {} at index {k} (a damaged checkpoint)",
                values[k]
            )));
        }
        out.push(NamedTensor {
            path: name,
            shape,
            values,
        });
    }
    r.end()?;
    Ok(out)
}

/// The checkpoint directory of a run.
pub fn dir(out: &Path) -> PathBuf {
    out.join("checkpoint")
}

/// Where [`save`] writes before swapping in, and where the previous checkpoint waits
/// during the swap.
fn staging(out: &Path) -> (PathBuf, PathBuf) {
    (out.join("checkpoint.tmp"), out.join("checkpoint.old"))
}

/// The manifest of a checkpoint directory: every other file's size and CRC-32.
pub const MANIFEST: &str = "manifest.json";

/// The files of a checkpoint being written; each is hashed into the manifest.
pub struct Files {
    dir: PathBuf,
    manifest: Manifest,
}

impl Files {
    /// Writes file `name` of the checkpoint with `body`, then fsyncs it.
    pub fn write(
        &mut self,
        name: &str,
        body: impl FnOnce(&mut FileWriter) -> io::Result<()>,
    ) -> io::Result<()> {
        let mut w = FileWriter::create(Site::Checkpoint, &self.dir.join(name))?;
        body(&mut w)?;
        self.manifest.insert(name.into(), w.finish()?);
        Ok(())
    }
}

/// Writes a checkpoint with `write` into `checkpoint.tmp`, then swaps it in. A save that
/// fails (a full disk) removes what it wrote of the new one.
pub fn save(out: &Path, write: impl FnOnce(&mut Files) -> io::Result<()>) -> io::Result<()> {
    let result = swap_in(out, write);
    if result.is_err() {
        let _ = fs::remove_dir_all(staging(out).0);
    }
    result
}

fn swap_in(out: &Path, write: impl FnOnce(&mut Files) -> io::Result<()>) -> io::Result<()> {
    let site = Site::Checkpoint;
    let ((tmp, old), current) = (staging(out), dir(out));
    if tmp.exists() {
        durable::remove_dir_all(site, &tmp)?;
    }
    durable::create_dir(site, &tmp)?;
    let mut files = Files {
        dir: tmp.clone(),
        manifest: Manifest::new(),
    };
    write(&mut files)?;
    let json = serde_json::to_vec_pretty(&files.manifest).map_err(io::Error::other)?;
    durable::write_new(site, &tmp.join(MANIFEST), &json)?;
    durable::sync_dir(site, &tmp)?;
    // `checkpoint` only ever appears by the rename of a complete one: while it exists the
    // older copy may go; while it does not, `checkpoint.old` is the only one and stays
    // until the new one is in place.
    if current.exists() {
        if old.exists() {
            durable::remove_dir_all(site, &old)?;
        }
        durable::rename(site, &current, &old)?;
    }
    durable::rename(site, &tmp, &current)?;
    if old.exists() {
        durable::remove_dir_all(site, &old)?;
        durable::sync_dir(site, out)?;
    }
    Ok(())
}

/// Checks a checkpoint directory against its manifest: with `checksums` every file's
/// CRC-32, else only that the manifest is whole and every file has its size (what a kill
/// can break). The error names the file.
pub fn verify(dir: &Path, checksums: bool) -> Result<(), String> {
    let path = dir.join(MANIFEST);
    let text = fs::read(&path).map_err(|e| {
        format!(
            "{}: {e} (an unfinished save, or a checkpoint written before manifests)",
            path.display()
        )
    })?;
    let manifest: Manifest =
        serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    // Every run has these; a run that collects also has its replays, which its resume
    // reads (an offline run has none).
    for name in [TENSORS, STATE] {
        if !manifest.contains_key(name) {
            return Err(format!("{}: does not list {name}", path.display()));
        }
    }
    for (name, entry) in &manifest {
        let file = dir.join(name);
        match checksums {
            true => durable::verify_file(&file, entry)?,
            false => durable::verify_size(&file, entry)?,
        }
    }
    Ok(())
}

/// The newest complete checkpoint of a run (`checkpoint`, or `checkpoint.old` if a swap
/// was interrupted), by manifest and sizes; [`find`] also checks the checksums.
pub fn latest(out: &Path) -> Option<PathBuf> {
    let (_, old) = staging(out);
    [dir(out), old]
        .into_iter()
        .find(|d| verify(d, false).is_ok())
}

/// The newest checkpoint whose every file matches its manifest's checksum; `Ok(None)`
/// when the run has none at all, an error naming the damaged file when it has only
/// damaged ones.
pub fn find(out: &Path) -> Result<Option<PathBuf>, String> {
    let (_, old) = staging(out);
    let mut first_err = None;
    for d in [dir(out), old] {
        if !d.exists() {
            continue;
        }
        match verify(&d, true) {
            Ok(()) => {
                if let Some(e) = &first_err {
                    eprintln!("note: {e}; using {}", d.display());
                }
                return Ok(Some(d));
            }
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    first_err.map_or(Ok(None), Err)
}
