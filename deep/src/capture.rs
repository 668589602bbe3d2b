//! Recording an update as a device graph and replaying it (burn 0.22's graph capture:
//! CUDA graphs on burn-cuda). A SAC-style update at the paper's shapes is thousands of
//! small kernels; issued one by one from the host they are launch-bound (BENCHMARKS.md,
//! "GPU updates per second"), replayed as one graph they are not.
//!
//! A graph replays against the buffers it was recorded with, so the update must read
//! every input from fixed buffers written between replays ([`crate::params::overwrite`]),
//! update its parameters and optimiser moments in their own buffers (modules by value, see
//! [`crate::params::Adam::step`]), read nothing back and copy nothing from the host while
//! recording ([`crate::constants`]). Backends without graphs (the CPU ones) refuse the
//! recording and the update runs as before.

use burn::tensor::Device;
use burn_backend::{Backend, BackendGraph};
use burn_dispatch::Dispatch;

/// Eager updates before the memory pools are set up for recording: the first compiles
/// every kernel and, with burn-cuda's `autotune`, benchmarks every tune key (fused kernels'
/// keys included). Benchmarking is refused while recording, so a key first met there fails
/// the recording; and autotune's scratch buffers made here stay out of the recording's
/// persistent pool (cubecl-runtime 0.11, `graph_prepare`: "prefer having kernels already
/// autotuned before").
pub const TUNE_UPDATES: usize = 2;

/// Eager updates after [`prepare`] and before the recording: they run the fused,
/// steady-state path whose buffers the recording reuses (burn's own `capture` helper
/// warms up 3 times for the same reason).
pub const WARMUP_UPDATES: usize = 3;

/// Updates an agent with `agent.capture_update` issues eagerly before it records; the
/// next one is recorded, and every later one replays the graph.
pub const UPDATES_BEFORE_RECORDING: usize = TUNE_UPDATES + WARMUP_UPDATES;

/// Sets the device's memory pools up for a later recording (after the tuning updates,
/// before the warm-up updates).
pub fn prepare(device: &Device) {
    // Only a backend with graphs does anything here; a failure shows up in `record`.
    let _ = Dispatch::graph_prepare(device.as_dispatch());
}

/// Records `update` as a graph. The recorded launches have not run: replay once to
/// apply them. `Err(None)`: the backend has no graphs; `Err(Some(reason))`: the recording
/// failed, and every buffer it would have written must be replaced before use.
pub fn record<T>(
    device: &Device,
    update: impl FnOnce() -> T,
) -> Result<(BackendGraph<Dispatch>, T), Option<String>> {
    let dispatch = device.as_dispatch();
    if Dispatch::graph_start_capture(dispatch).is_err() {
        return Err(None);
    }
    let outputs = update();
    match Dispatch::graph_stop_capture(dispatch) {
        Ok(graph) => Ok((graph, outputs)),
        Err(e) => Err(Some(e.to_string())),
    }
}

/// A recorded update with the outputs it overwrites on every replay.
pub struct Recorded<T> {
    pub graph: BackendGraph<Dispatch>,
    pub outputs: T,
}

impl<T> Recorded<T> {
    /// Runs the recorded update once more.
    pub fn replay(&self, device: &Device) {
        // SAFETY: the buffers the graph reads and writes are the agent's: its modules
        // (updated in place, never replaced while the graph lives: restoring a checkpoint
        // drops the graph), its input buffers (written in place on this thread's stream
        // before the replay) and `outputs`, which this struct keeps alive.
        unsafe { Dispatch::graph_replay(device.as_dispatch(), &self.graph) }
            .expect("replaying a recorded update graph");
    }
}
