//! The CLI's error: one line, printed as `error: …`, exit status 2.

use std::fmt::Display;

#[derive(Debug)]
pub struct CliError(pub String);

impl CliError {
    pub fn new(message: impl Display) -> Self {
        Self(message.to_string())
    }
}

pub type CliResult = Result<std::process::ExitCode, CliError>;
