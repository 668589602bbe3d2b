//! The MDP JSON file format read by `successrl solve` and written by the generators.
//!
//! `{"gamma": g, "rewards": [[n×m]], "transitions": [[[n×m×n]]], "terminal": [n bools]
//! (optional), "policy": [[n×m]] (optional, uniform if absent), "reward_range": [lo, hi]
//! (optional; default [min(0, min r), max(0, max r)])}` with `lo = −R₋`, `hi = R₊`.

use crate::mdp::{Mdp, MdpError, Policy};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The on-disk form, before validation.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MdpFile {
    pub gamma: f64,
    pub rewards: Vec<Vec<f64>>,
    pub transitions: Vec<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terminal: Option<Vec<bool>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_range: Option<[f64; 2]>,
}

/// A failure to load an MDP file; the message starts with the file's path.
#[derive(Debug, Error)]
pub enum LoadError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: invalid JSON: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: {source}")]
    Invalid { path: PathBuf, source: MdpError },
}

impl MdpFile {
    /// Validates the file's contents into an MDP and its policy.
    pub fn into_mdp(self) -> Result<(Mdp, Policy), MdpError> {
        let range = self.reward_range.map(|[lo, hi]| (lo, hi));
        let mdp = Mdp::new(
            self.gamma,
            &self.rewards,
            &self.transitions,
            self.terminal.as_deref(),
            range,
        )?;
        let policy = match &self.policy {
            Some(p) => Policy::new(&mdp, p)?,
            None => Policy::uniform(&mdp),
        };
        Ok((mdp, policy))
    }

    /// The file form of an MDP and policy (terminal and range always written).
    pub fn from_mdp(mdp: &Mdp, policy: &Policy) -> Self {
        let range = mdp.range();
        Self {
            gamma: mdp.gamma(),
            rewards: mdp.rewards_nested(),
            transitions: mdp.transitions_nested(),
            terminal: Some(mdp.terminal().to_vec()),
            policy: Some(policy.nested()),
            reward_range: Some([range.lo, range.hi]),
        }
    }
}

/// Reads and validates an MDP file.
pub fn load(path: &Path) -> Result<(Mdp, Policy), LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text).map_err(|e| match e {
        ParseError::Json(source) => LoadError::Json {
            path: path.to_path_buf(),
            source,
        },
        ParseError::Invalid(source) => LoadError::Invalid {
            path: path.to_path_buf(),
            source,
        },
    })
}

/// Why a JSON text is not a valid MDP.
#[derive(Debug, Error)]
pub enum ParseError {
    #[error("invalid JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Invalid(#[from] MdpError),
}

/// Parses and validates MDP JSON text.
pub fn parse(text: &str) -> Result<(Mdp, Policy), ParseError> {
    let file: MdpFile = serde_json::from_str(text)?;
    Ok(file.into_mdp()?)
}
