//! Recording the update as a device graph and replaying it ([`crate::capture`]): where an
//! agent is in doing so, and the by-value module updates a recorded graph needs (its
//! parameters updated in their own buffers).

use super::Agent;
use super::outputs::Outputs;
use crate::config::AgentConfig;

/// Where an agent is in recording its update as a graph.
pub(super) enum Capture {
    /// Updates run as they are issued (`agent.capture_update = false`, a backend without
    /// graphs, or a recording that failed).
    Off,
    /// Eager updates before recording (`n` done): the first tune the kernels, the later
    /// ones fill the memory pools with every buffer the update needs (nothing may be
    /// allocated while recording); see [`crate::capture::UPDATES_BEFORE_RECORDING`].
    WarmingUp(usize),
    /// The next update is recorded.
    Record,
    /// The recorded update, replayed from now on.
    Recorded(Box<crate::capture::Recorded<Outputs>>),
}

impl Capture {
    pub(super) fn initial(config: &AgentConfig) -> Self {
        match config.capture_update {
            true => Capture::WarmingUp(0),
            false => Capture::Off,
        }
    }
}

impl Agent {
    /// Records the update (its inputs already written) as a graph and runs it; on a
    /// backend without graphs, or a recording that fails (named on stderr once), restores
    /// the state from before the attempt and goes on without.
    pub(super) fn record(&mut self) -> Outputs {
        let before = self.snapshot();
        let steps = self.adam_steps();
        let device = self.device.clone();
        match crate::capture::record(&device, || self.queue(true)) {
            Ok((graph, outputs)) => {
                self.replay(Box::new(crate::capture::Recorded { graph, outputs }))
            }
            Err(reason) => {
                if let Some(reason) = reason {
                    eprintln!("warning: update graph not recorded, updating without: {reason}");
                }
                self.restore(before, steps)
                    .expect("a snapshot restores into its own agent");
                self.capture = Capture::Off;
                self.queue(false)
            }
        }
    }

    /// Runs the recorded update and keeps it for the next one.
    pub(super) fn replay(&mut self, recorded: Box<crate::capture::Recorded<Outputs>>) -> Outputs {
        recorded.replay(&self.device);
        let outputs = recorded.outputs.clone();
        self.capture = Capture::Recorded(recorded);
        outputs
    }
}

/// Runs `f` on the module in `slot` by value and puts the result back: a module that only
/// `f` holds has its parameters updated in their own buffers (a clone still alive would
/// force a copy), which a recorded update graph needs.
pub(super) fn by_value<M, R>(slot: &mut M, f: impl FnOnce(M) -> (M, R)) -> R {
    // A panic inside `f` would leave `slot` moved out: abort rather than unwind past it.
    struct AbortOnUnwind;
    impl Drop for AbortOnUnwind {
        fn drop(&mut self) {
            std::process::abort();
        }
    }
    let guard = AbortOnUnwind;
    // SAFETY: the value read out of `slot` is written back before `slot` is used again;
    // if `f` unwinds, the guard aborts the process before anything can observe `slot`.
    let out = unsafe {
        let (module, out) = f(std::ptr::read(slot));
        std::ptr::write(slot, module);
        out
    };
    std::mem::forget(guard);
    out
}
