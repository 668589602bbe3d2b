//! Deep success-function agents on [burn](https://burn.dev): the SAC-style runner of the
//! paper's Appendix A with every value-learning rule, on one code path for every backend
//! (burn 0.22 keeps the backend in the [`burn::tensor::Device`]).
//!
//! Where to start reading: [`train`], the one training loop over a task set (a single
//! task is a set of one), top to bottom; the parts it calls are the modules of [`run`]
//! (the protocol's phases and batch sources, acting in the simulators, evaluation and the
//! measurements after it, the run directory's lifecycle). Then [`agent`], the update of
//! Appendix A.2 (its steps in order in `agent/update.rs`), and [`heads`], each rule as a
//! critic head, one file per rule, over [`targets`] and [`losses`], the tensor forms of
//! the shared scalar rules in
//! [`successrl_tabular::targets`] and [`successrl_tabular::losses`] (tested row by row
//! against them).
//!
//! The building blocks: [`task_set`] the tasks one agent trains on and their reward
//! bounds; [`actor`], [`critic`], [`nets`] the networks (with [`layer_norm`], the
//! LayerNorm composed or as fused CUDA kernels, and [`dense`], the dense layers' products,
//! burn's or cuBLASLt's; [`implementation`] chooses between the two forms, [`device_kind`]
//! says where they run); [`params`] Adam, Polyak averaging and
//! parameter snapshots; [`capture`] recording the update as a device graph (with
//! [`constants`], the device-resident constant rows it needs); `matmul_probe` (feature
//! `probes`) timing the layers' products alone; [`replay`] the buffers; [`dataset`] the
//! offline datasets and their importers; [`env`](mod@env) the environment interface;
//! [`config`] the hyper-parameters; [`checkpoint`] save and resume, over [`durable`]
//! (atomic replacement, checksums, fault injection), [`export`] the actor as
//! safetensors; [`sinks`] the metrics' TensorBoard and W&B copies; [`lock`] one writer
//! per run directory; [`stop_request`] checkpoint-and-exit on SIGTERM, SIGUSR1 and
//! SIGINT; [`seeds`] every seed a run derives; [`platform`] what a CPU run's bytes
//! depend on; [`calibration`] a trained critic's success predictions against Monte Carlo
//! targets of its own rollouts.

pub mod actor;
pub mod agent;
pub mod backend;
mod binfile;
pub mod calibration;
pub mod capture;
pub mod checkpoint;
pub mod config;
pub mod constants;
pub mod critic;
pub mod dataset;
pub mod dense;
pub mod device_kind;
pub mod durable;
pub mod env;
pub mod export;
pub mod heads;
pub mod implementation;
pub mod layer_norm;
pub mod lock;
pub mod losses;
#[cfg(feature = "probes")]
pub mod matmul_probe;
pub mod multi_tensor;
pub mod nets;
pub mod noise;
pub mod params;
pub mod phase_marks;
pub mod platform;
#[cfg(all(feature = "cuda", not(feature = "fusion")))]
mod raw_cuda;
pub mod replay;
pub mod run;
pub mod seeds;
pub mod sinks;
pub mod special;
pub mod stop_request;
pub mod targets;
pub mod task_set;
pub mod train;
