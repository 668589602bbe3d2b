//! The parts of a training run that [`crate::train`]'s one loop reads top to bottom: the
//! protocol's phases and batch sources (`schedule`), acting in the tasks' simulators
//! (`collect`), evaluation (`evaluate`) and what is measured after it ([`hooks`]), the
//! rows it writes ([`metrics`]), the offline data (`offline`), the loop's checkpointed
//! state (`state`), the run directory's lifecycle and file names ([`dir`]), evaluation
//! videos ([`video`]) and a finished run read back ([`trained`]).

pub(crate) mod collect;
pub mod dir;
pub(crate) mod evaluate;
pub mod hooks;
pub mod metrics;
pub(crate) mod offline;
pub(crate) mod schedule;
pub(crate) mod state;
pub mod trained;
pub mod video;

pub use dir::files;
