//! A process-wide choice between two implementations of the same arithmetic: burn's
//! composed tensor operations, or the project's fused backend operation (the LayerNorm's
//! kernels, the dense layers' cuBLASLt products). An implementation choice, not a
//! hyper-parameter: the CLI reads it from an environment variable for every command.

use std::sync::atomic::{AtomicBool, Ordering};

/// Which of the two implementations runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Implementation {
    /// burn's tensor operations, on every backend.
    Composed,
    /// The fused operation, on the devices it is built for (the composed form elsewhere).
    Fused,
}

impl Implementation {
    /// The value of the environment variable `env`, as [`Implementation::name`] writes it.
    pub fn parse(env: &str, value: &str) -> Result<Self, String> {
        match value {
            "composed" => Ok(Self::Composed),
            "fused" => Ok(Self::Fused),
            other => Err(format!("{env}={other}: expected `composed` or `fused`")),
        }
    }

    /// The value [`Implementation::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            Self::Composed => "composed",
            Self::Fused => "fused",
        }
    }
}

/// One process-wide choice, [`Implementation::Fused`] until [`Choice::select`] or its
/// environment variable ([`Choice::read_environment`]) says otherwise.
pub struct Choice {
    env: &'static str,
    fused: AtomicBool,
}

impl Choice {
    /// The choice the environment variable `env` can set, fused until then.
    pub const fn fused(env: &'static str) -> Self {
        Self {
            env,
            fused: AtomicBool::new(true),
        }
    }

    /// Sets the implementation from now on, in the whole process.
    pub fn select(&self, implementation: Implementation) {
        self.fused
            .store(implementation == Implementation::Fused, Ordering::Relaxed);
    }

    /// The implementation [`Choice::select`] last set.
    pub fn selected(&self) -> Implementation {
        match self.fused.load(Ordering::Relaxed) {
            true => Implementation::Fused,
            false => Implementation::Composed,
        }
    }

    /// Selects the implementation the environment variable names, if it is set; a value
    /// [`Implementation::parse`] refuses is an error naming the variable.
    pub fn read_environment(&self) -> Result<(), String> {
        if let Some(value) = std::env::var_os(self.env) {
            self.select(Implementation::parse(self.env, &value.to_string_lossy())?);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_environment_value_is_checked() {
        for choice in [Implementation::Composed, Implementation::Fused] {
            assert_eq!(Implementation::parse("X", choice.name()), Ok(choice));
        }
        let err = Implementation::parse("SUCCESSRL_X", "fast").unwrap_err();
        assert!(err.contains("SUCCESSRL_X=fast"), "{err}");
        let choice = Choice::fused("SUCCESSRL_X");
        assert_eq!(choice.selected(), Implementation::Fused);
        choice.select(Implementation::Composed);
        assert_eq!(choice.selected(), Implementation::Composed);
    }
}
