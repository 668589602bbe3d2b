//! Helpers shared by the CLI test crates.
// Each test crate compiles this module and uses a subset of it.
#![allow(dead_code)]

use std::process::{Command, Output};

/// Runs the built `successrl` binary.
pub fn successrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_successrl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}
