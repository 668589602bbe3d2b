//! The commands over exact tabular theory (`successrl_tabular`): `solve` an MDP file
//! exactly, `verify` every theorem check on random MDPs, compute the shared `targets`
//! for a CSV of transitions, `generate` a family MDP as MDP JSON.

pub mod generate;
pub mod solve;
pub mod targets;
pub mod verify;
