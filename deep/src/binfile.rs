//! The little-endian binary layout of the checkpoint's `tensors.bin` and `replay.bin`: an
//! 8-byte magic, then `u64` lengths and `f32` columns. Every length read is checked
//! against the bytes left in the file before anything is allocated, so a damaged length
//! field is an error naming the file, never an allocation of its size.

use std::fs;
use std::io::{self, BufReader, Read, Write};
use std::path::{Path, PathBuf};

/// A checkpoint file read with its remaining length known, so that no length field can
/// ask for more than the file holds.
pub(crate) struct Reader {
    r: BufReader<fs::File>,
    left: u64,
    path: PathBuf,
}

impl Reader {
    pub(crate) fn open(path: &Path, magic: &[u8; 8]) -> Result<Self, String> {
        let file = fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let left = file
            .metadata()
            .map_err(|e| format!("{}: {e}", path.display()))?
            .len();
        let mut r = Self {
            r: BufReader::new(file),
            left,
            path: path.to_path_buf(),
        };
        let got = r
            .bytes(8, "magic")
            .map_err(|_| r.err("not a successrl file (shorter than its magic)".into()))?;
        if got != magic {
            return Err(r.err(format!(
                "not a successrl {} file",
                String::from_utf8_lossy(&magic[3..6])
            )));
        }
        Ok(r)
    }

    pub(crate) fn err(&self, e: String) -> String {
        format!("{}: {e}", self.path.display())
    }

    /// `count` items of at least `size` bytes must fit in what is left.
    pub(crate) fn fits(&self, count: u64, size: u64, what: &str) -> Result<(), String> {
        match count.checked_mul(size) {
            Some(n) if n <= self.left => Ok(()),
            _ => Err(self.err(format!(
                "{what} {count} needs {} bytes or more, the file has {} left (damaged)",
                count.saturating_mul(size),
                self.left
            ))),
        }
    }

    pub(crate) fn bytes(&mut self, n: u64, what: &str) -> Result<Vec<u8>, String> {
        if n > self.left {
            return Err(self.err(format!(
                "{what}: {n} bytes asked, the file has {} left (truncated or damaged)",
                self.left
            )));
        }
        let mut buf = vec![0; n as usize];
        self.r
            .read_exact(&mut buf)
            .map_err(|e| self.err(format!("{what}: {e}")))?;
        self.left -= n;
        Ok(buf)
    }

    pub(crate) fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.bytes(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }

    pub(crate) fn f32s(&mut self, what: &str) -> Result<Vec<f32>, String> {
        let n = self.u64(what)?;
        self.fits(n, 4, &format!("{what}: length"))?;
        Ok(self
            .bytes(n * 4, what)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    pub(crate) fn end(&self) -> Result<(), String> {
        if self.left != 0 {
            return Err(self.err(format!("{} bytes after the last item", self.left)));
        }
        Ok(())
    }
}

pub(crate) fn put_u64(w: &mut impl Write, v: u64) -> io::Result<()> {
    w.write_all(&v.to_le_bytes())
}

pub(crate) fn put_f32s(w: &mut impl Write, v: &[f32]) -> io::Result<()> {
    put_u64(w, v.len() as u64)?;
    for x in v {
        w.write_all(&x.to_le_bytes())?;
    }
    Ok(())
}
