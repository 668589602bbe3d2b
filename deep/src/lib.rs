//! Deep success-function agents on [burn](https://burn.dev) (CPU build: the flex backend).
//!
//! This crate will hold the burn deep runner (issue 4). For now it holds [`targets`]: the
//! value-target rules as batched f32 tensor forms of [`successrl_tabular::targets`], the
//! one home of each formula. They keep its semantics and are tested against it row by row
//! (`tests/targets_match_scalar.rs`).

pub mod targets;
