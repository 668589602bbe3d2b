//! The Weights & Biases sink: W&B has no Rust client, so a Python sidecar
//! (`successrl_sim.wandb_sink`) reads one JSON object per line on its stdin — first
//! `{"init": {...}}`, then `{"step": N, "log": {tag: value}}` per metrics row — and calls
//! `wandb.init` / `run.log` / `run.finish`.
//!
//! It must never stop or slow the run: rows go through a bounded queue to a writer
//! thread (a full queue drops the row), the writer thread blocks `SIGPIPE` so a sidecar
//! that died costs an `EPIPE`, not the process (the CLI restores `SIGPIPE`'s default
//! action), and either case prints one warning and the run goes on without W&B.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Rows the queue holds while the sidecar is busy (a W&B upload stall); evaluations come
/// seconds apart, so this is minutes of backlog.
const QUEUE: usize = 1024;

/// A running sidecar.
pub struct Sidecar {
    tx: Option<SyncSender<String>>,
    writer: Option<JoinHandle<()>>,
    child: Child,
    warnings: Arc<Mutex<Vec<String>>>,
    /// Names the log file in warnings.
    log: String,
}

impl Sidecar {
    /// Starts `command` (stdin piped, stdout and stderr appended to `log`) and queues
    /// `init` as its first line.
    pub fn spawn(
        mut command: Command,
        init: &serde_json::Value,
        log: &Path,
    ) -> Result<Self, String> {
        let named = |e: std::io::Error| format!("{}: {e}", log.display());
        let out = File::options()
            .create(true)
            .append(true)
            .open(log)
            .map_err(named)?;
        let err = out.try_clone().map_err(named)?;
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(out)
            .stderr(err)
            .spawn()
            .map_err(|e| format!("{:?}: {e}", command.get_program()))?;
        let stdin = child.stdin.take().expect("stdin is piped");
        let warnings = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = mpsc::sync_channel(QUEUE);
        let log = log.display().to_string();
        let writer = {
            let (warnings, log) = (warnings.clone(), log.clone());
            std::thread::Builder::new()
                .name("wandb-sidecar".into())
                .spawn(move || write_lines(stdin, rx, &warnings, &log))
                .map_err(|e| format!("W&B sidecar writer thread: {e}"))?
        };
        let mut sidecar = Self {
            tx: Some(tx),
            writer: Some(writer),
            child,
            warnings,
            log,
        };
        sidecar.send(serde_json::json!({ "init": init }));
        Ok(sidecar)
    }

    /// Queues one message; never blocks.
    pub fn send(&mut self, message: serde_json::Value) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(message.to_string()) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => warn(
                &self.warnings,
                format!(
                    "the W&B sidecar is {QUEUE} rows behind; dropping rows until it catches up \
                     (its output: {})",
                    self.log
                ),
            ),
            // The writer saw the sidecar die and has warned.
            Err(TrySendError::Disconnected(_)) => self.tx = None,
        }
    }

    /// The warnings printed so far (each once).
    pub fn warnings(&self) -> Vec<String> {
        self.warnings.lock().map(|w| w.clone()).unwrap_or_default()
    }

    /// Closes the sidecar's stdin (it then finishes the W&B run) and waits up to `wait`
    /// for it to exit; one still running after that is left to finish on its own.
    pub fn finish(&mut self, wait: Duration) {
        self.tx = None;
        let until = Instant::now() + wait;
        if let Some(w) = self.writer.take() {
            // The writer ends once the queue is drained or the sidecar is gone.
            while !w.is_finished() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(10));
            }
            if w.is_finished() {
                let _ = w.join();
            }
        }
        while Instant::now() < until {
            match self.child.try_wait() {
                Ok(Some(status)) => {
                    // A sidecar that failed after its last read (or before its first).
                    if !status.success() {
                        warn(
                            &self.warnings,
                            format!(
                                "the W&B sidecar stopped ({status}); the run went on without \
                                 W&B (its output: {})",
                                self.log
                            ),
                        );
                    }
                    return;
                }
                Err(_) => return,
                Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        eprintln!(
            "note: the W&B sidecar is still finishing after {wait:?}; it goes on in the \
             background (its output: {})",
            self.log
        );
    }
}

impl Drop for Sidecar {
    fn drop(&mut self) {
        if self.writer.is_some() {
            self.finish(Duration::from_secs(30));
        }
    }
}

/// Prints `message` once per sidecar.
fn warn(warnings: &Mutex<Vec<String>>, message: String) {
    if let Ok(mut w) = warnings.lock()
        && w.is_empty()
    {
        eprintln!("warning: {message}");
        w.push(message);
    }
}

fn write_lines(stdin: ChildStdin, rx: Receiver<String>, warnings: &Mutex<Vec<String>>, log: &str) {
    block_sigpipe();
    let mut stdin = BufWriter::new(stdin);
    for line in rx {
        if writeln!(stdin, "{line}")
            .and_then(|()| stdin.flush())
            .is_err()
        {
            warn(
                warnings,
                format!("the W&B sidecar stopped; the run goes on without W&B (its output: {log})"),
            );
            return;
        }
    }
}

/// Blocks `SIGPIPE` in the calling thread: a write to a closed pipe is then the error
/// `EPIPE` (the signal, directed at this thread, stays pending and goes with it).
fn block_sigpipe() {
    // SAFETY: plain libc calls on a local, initialised signal set.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGPIPE);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sidecar(script: &str, log: &Path) -> Sidecar {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        Sidecar::spawn(c, &serde_json::json!({ "id": "x" }), log).unwrap()
    }

    /// A sidecar that reads nothing: logging never waits for it, the rows past the queue
    /// are dropped with one warning.
    #[test]
    fn a_stalled_sidecar_never_blocks_the_run() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = sidecar("sleep 5", &dir.path().join("log"));
        let t = Instant::now();
        for step in 0..20 * QUEUE {
            s.send(serde_json::json!({ "step": step, "log": { "eval/return": 1.5 } }));
        }
        assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
        let w = s.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("behind"), "{w:?}");
        s.finish(Duration::from_millis(50));
    }

    /// A sidecar that died: one warning, and the writes after it are no-ops. (With
    /// SIGPIPE's default action, as in the CLI, the process lives on: `tests/logsinks.rs`
    /// at the top level; this test binary ignores SIGPIPE, as Rust programs do.)
    #[test]
    fn a_dead_sidecar_costs_one_warning() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = sidecar("exit 0", &dir.path().join("log"));
        let _ = s.child.wait();
        for step in 0..100 {
            s.send(serde_json::json!({ "step": step, "log": {} }));
            std::thread::sleep(Duration::from_millis(1));
        }
        s.finish(Duration::from_secs(5));
        let w = s.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("stopped"), "{w:?}");
    }
}
