//! TensorBoard event files: TFRecord framing (`u64` length, masked CRC-32C of the length,
//! the serialized `tensorflow.Event`, masked CRC-32C of the data; TensorFlow's
//! `core/lib/io/record_writer.cc`) of the few `Event`/`Summary`/`SessionLog` fields a
//! scalar log needs, declared with prost's derive at their numbers in TensorFlow's
//! `event.proto` and `summary.proto`.
//!
//! One file per session, as TensorFlow's own writers do: a resumed session opens a new
//! file whose first event after the version is `SessionLog.START` at the first step it
//! will log, so TensorBoard's reader drops the steps an earlier, killed session logged
//! after the checkpoint the run resumed from (`purge_orphaned_data`, on by default).
//! Records are appended as they come; a kill can only leave a torn last record, which
//! the reader skips.

use prost::Message;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// `tensorflow.Event`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "What", tags = "3, 5, 7")]
    pub what: Option<What>,
}

/// `Event.what`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
    #[prost(message, tag = "7")]
    SessionLog(SessionLog),
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<Value>,
}

/// `tensorflow.Summary.Value` with only its `simple_value` member of the `value` oneof
/// (the same bytes on the wire).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Value {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// `tensorflow.SessionLog` (status only).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SessionLog {
    #[prost(int32, tag = "1")]
    pub status: i32,
}

/// `SessionLog.SessionStatus.START`.
pub const SESSION_START: i32 = 1;

/// The file-name prefix TensorBoard looks for.
pub const PREFIX: &str = "events.out.tfevents.";

/// An open event file of one session.
pub struct EventWriter {
    file: File,
    pub path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing): the file version, then, for a
    /// session resumed at `resume_step`, `SessionLog.START` at `resume_step + 1` (the
    /// reader keeps the earlier sessions' steps `≤ resume_step`, those of the checkpoint).
    /// A fresh run (`None`) first removes the event files of an earlier attempt.
    pub fn create(dir: &Path, resume_step: Option<usize>) -> io::Result<Self> {
        fs::create_dir_all(dir)?;
        let earlier = event_files(dir)?;
        if resume_step.is_none() {
            for f in &earlier {
                fs::remove_file(f)?;
            }
        }
        // The reader loads a directory's files in name order and the name leads with the
        // time in seconds: a session started within the same second as the last one still
        // sorts after it.
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let last = match resume_step {
            Some(_) => earlier.iter().filter_map(|p| stamp(p)).max(),
            None => None,
        };
        let secs = last.map_or(now, |l| now.max(l + 1));
        let path = dir.join(format!("{PREFIX}{secs:010}.{}", hostname()));
        let file = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(&path)?;
        let mut w = Self { file, path };
        w.write(&Event {
            wall_time: wall_time(),
            step: 0,
            what: Some(What::FileVersion("brain.Event:2".into())),
        })?;
        if let Some(step) = resume_step {
            w.write(&Event {
                wall_time: wall_time(),
                step: step as i64 + 1,
                what: Some(What::SessionLog(SessionLog {
                    status: SESSION_START,
                })),
            })?;
        }
        Ok(w)
    }

    /// One event holding the `(tag, value)` scalars at `step`.
    pub fn scalars(&mut self, step: usize, values: &[(String, f32)]) -> io::Result<()> {
        let value = values
            .iter()
            .map(|(tag, v)| Value {
                tag: tag.clone(),
                simple_value: Some(*v),
            })
            .collect();
        self.write(&Event {
            wall_time: wall_time(),
            step: step as i64,
            what: Some(What::Summary(Summary { value })),
        })
    }

    fn write(&mut self, event: &Event) -> io::Result<()> {
        self.file.write_all(&record(&event.encode_to_vec()))
    }
}

/// One TFRecord: length, its masked CRC, the data, its masked CRC (all little-endian).
pub fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(data.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked_crc(&len).to_le_bytes());
    r.extend_from_slice(data);
    r.extend_from_slice(&masked_crc(data).to_le_bytes());
    r
}

/// TFRecord's CRC-32C, rotated right by 15 bits plus a constant (so that a CRC of data
/// holding CRCs stays well distributed; `core/lib/hash/crc32c.h`).
pub fn masked_crc(bytes: &[u8]) -> u32 {
    crc32c::crc32c(bytes)
        .rotate_right(15)
        .wrapping_add(0xa282_ead8)
}

/// The event files of `dir`.
pub fn event_files(dir: &Path) -> io::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with(PREFIX) {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// The seconds field of an event file's name.
fn stamp(path: &Path) -> Option<u64> {
    let name = path.file_name()?.to_str()?;
    name.strip_prefix(PREFIX)?.split('.').next()?.parse().ok()
}

fn wall_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The host name, reduced to characters that are safe in a file name.
fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it
    // or truncates, and only the bytes before the first NUL are read.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len() - 1) } == 0;
    let end = buf.iter().position(|&b| b == 0).unwrap_or(0);
    let name: String = String::from_utf8_lossy(&buf[..end])
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .collect();
    if ok && !name.is_empty() {
        name
    } else {
        "localhost".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CRC-32C check value of `123456789` (0xe3069283, RFC 3720 B.4) and its mask
    /// (rotated right by 15, plus 0xa282ead8), worked out by hand.
    #[test]
    fn masked_crc_of_a_known_input() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn a_record_frames_its_data() {
        let r = record(b"abc");
        assert_eq!(r.len(), 3 + 16);
        assert_eq!(u64::from_le_bytes(r[..8].try_into().unwrap()), 3);
        assert_eq!(&r[12..15], b"abc");
        let crc = u32::from_le_bytes(r[15..].try_into().unwrap());
        assert_eq!(crc, masked_crc(b"abc"));
    }

    #[test]
    fn resumed_sessions_sort_after_earlier_ones() {
        let dir = tempfile::tempdir().unwrap();
        let first = EventWriter::create(dir.path(), None).unwrap().path;
        let second = EventWriter::create(dir.path(), Some(10)).unwrap().path;
        assert!(second > first, "{second:?} sorts after {first:?}");
        assert_eq!(
            event_files(dir.path()).unwrap(),
            vec![first.clone(), second]
        );
        // A fresh start drops both.
        let third = EventWriter::create(dir.path(), None).unwrap().path;
        assert_eq!(event_files(dir.path()).unwrap(), vec![third]);
    }
}
