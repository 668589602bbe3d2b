//! Stopping on request: SIGTERM (a preemption, `scancel`, a container stop), SIGUSR1
//! (Slurm's pre-timeout `--signal=USR1@SECONDS`) and SIGINT (Ctrl-C) ask a run to save a
//! checkpoint where it is and exit, so that `--resume` (or a requeued Slurm job)
//! continues it bit-identically. The training loops poll [`requested`] once per step; the
//! handler only stores the signal's number (async-signal-safe, `signal-hook`). A second
//! Ctrl-C while the first is being served ends the process at once (the last complete
//! checkpoint stays on disk, module `checkpoint`); repeated SIGTERMs do not, because a
//! scheduler may deliver one to every process of a job and another through its batch
//! script, and its SIGKILL after the grace time is the hard stop.

use std::process::Command;
use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The signals that ask for a stop.
pub const SIGNALS: [i32; 3] = [libc::SIGTERM, libc::SIGUSR1, libc::SIGINT];

/// Any stop signal received (read by the second signal's "stop now"), and which came
/// first (0: none).
struct Flags {
    any: Arc<AtomicBool>,
    first: Arc<AtomicUsize>,
}

fn flags() -> &'static Flags {
    static FLAGS: OnceLock<Flags> = OnceLock::new();
    FLAGS.get_or_init(|| Flags {
        any: Arc::new(AtomicBool::new(false)),
        first: Arc::new(AtomicUsize::new(0)),
    })
}

/// Installs the handlers (idempotent). Until it is called, [`requested`] stays `None` and
/// the signals keep their default actions.
pub fn install() -> Result<(), String> {
    static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();
    INSTALLED
        .get_or_init(|| {
            let f = flags();
            for sig in SIGNALS {
                let err = |e: std::io::Error| format!("installing the {} handler: {e}", name(sig));
                if sig == libc::SIGINT {
                    // Registered first, so it sees the flag as an earlier signal left it:
                    // set means "stop now".
                    signal_hook::flag::register_conditional_shutdown(
                        sig,
                        128 + sig,
                        Arc::clone(&f.any),
                    )
                    .map_err(err)?;
                }
                signal_hook::flag::register(sig, Arc::clone(&f.any)).map_err(err)?;
                // Keeps the first signal's number: a later one overwrites only a 0.
                let first = Arc::clone(&f.first);
                // SAFETY: the action is one atomic compare-exchange (async-signal-safe).
                unsafe {
                    signal_hook::low_level::register(sig, move || {
                        let _ = first.compare_exchange(
                            0,
                            sig as usize,
                            Ordering::SeqCst,
                            Ordering::SeqCst,
                        );
                    })
                }
                .map_err(err)?;
            }
            Ok(())
        })
        .clone()
}

/// The stop signal received, if any.
pub fn requested() -> Option<i32> {
    match flags().first.load(Ordering::SeqCst) {
        0 => None,
        sig => Some(sig as i32),
    }
}

/// `SIGTERM`, `SIGUSR1`, `SIGINT` or the number.
pub fn name(sig: i32) -> String {
    match sig {
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGUSR1 => "SIGUSR1".into(),
        libc::SIGINT => "SIGINT".into(),
        n => format!("signal {n}"),
    }
}

/// The exit status of a run stopped by `sig`: the shell's 128 + signal, so that a
/// caller (a batch script, `sweep --run`) tells it from a finished and a failed run.
pub fn exit_code(sig: i32) -> u8 {
    (128 + sig).clamp(0, 255) as u8
}

/// Makes a child process ignore the stop signals: a helper (the simulator bridge, a log
/// sidecar) must outlive the parent's checkpoint, and Slurm and a terminal signal every
/// process of the job or group, not only ours. The child ends when the parent closes
/// its pipes.
pub fn shield(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: between fork and exec only `signal(2)`, which is async-signal-safe; an
    // ignored disposition survives exec (and Python keeps an ignored SIGINT ignored).
    unsafe {
        cmd.pre_exec(|| {
            for sig in SIGNALS {
                libc::signal(sig, libc::SIG_IGN);
            }
            Ok(())
        })
    }
}
