//! Reading a child's pipe with a deadline, spinning briefly before sleeping.
//!
//! On virtual machines a process asleep on another core takes tens of microseconds to
//! wake (measured: a bridged Pendulum step cost 110 µs against 17 µs in-process), more
//! than a simulator step. Both ends of the bridge therefore poll for a short while
//! before they block, so a quick answer is picked up without a wake-up; `poll(2)` with
//! the remaining time then gives the timeout.

use std::fs::File;
use std::io::{self, Read};
use std::os::fd::{AsRawFd, OwnedFd};
use std::process::ChildStdout;
use std::thread;
use std::time::{Duration, Instant};

/// How long a read polls before sleeping in `poll(2)`: longer than most simulator steps
/// (Meta-World's take about 1.2 ms on the 2-core machine).
pub const SPIN: Duration = Duration::from_millis(2);

pub struct PipeReader {
    file: File,
    /// Reads fail with [`io::ErrorKind::TimedOut`] after this instant.
    pub deadline: Option<Instant>,
}

impl PipeReader {
    pub fn new(stdout: ChildStdout) -> io::Result<Self> {
        let fd = OwnedFd::from(stdout);
        // SAFETY: fcntl on a descriptor this function owns; only the O_NONBLOCK flag
        // changes.
        unsafe {
            let flags = libc::fcntl(fd.as_raw_fd(), libc::F_GETFL);
            if flags < 0 || libc::fcntl(fd.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK) < 0
            {
                return Err(io::Error::last_os_error());
            }
        }
        Ok(Self {
            file: File::from(fd),
            deadline: None,
        })
    }

    /// Sleeps until the pipe is readable (or closed) or the deadline passes.
    fn wait(&self) -> io::Result<()> {
        loop {
            let ms = match self.deadline {
                None => -1,
                Some(d) => {
                    let left = d.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Err(io::ErrorKind::TimedOut.into());
                    }
                    left.as_millis().clamp(1, i32::MAX as u128) as i32
                }
            };
            let mut pfd = libc::pollfd {
                fd: self.file.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd for the duration of the call.
            match unsafe { libc::poll(&mut pfd, 1, ms) } {
                n if n > 0 => return Ok(()),
                0 => continue, // the deadline check above ends the loop
                _ => {
                    let e = io::Error::last_os_error();
                    if e.kind() != io::ErrorKind::Interrupted {
                        return Err(e);
                    }
                }
            }
        }
    }
}

impl Read for PipeReader {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let started = Instant::now();
        loop {
            match self.file.read(buf) {
                Ok(n) => return Ok(n),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
            if started.elapsed() < SPIN {
                // Polling, but any other runnable work on this core goes first.
                thread::yield_now();
            } else {
                self.wait()?;
            }
        }
    }
}
