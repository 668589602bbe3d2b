//! Evaluation videos (`train --video N`): the first episode of every `N`-th evaluation as
//! `videos/step_STEP.mp4`, written through a `.partial` file and renamed when complete.

use crate::env::bridge::{self, BridgeOptions, Render};
use crate::env::{self};
use std::fs;
use std::num::NonZeroUsize;
use std::path::Path;

/// Evaluation videos: the first episode of evaluations 0, n, 2n, … (counted over the
/// whole run, resumes included) as `videos/step_N.mp4`, N the training step.
#[derive(Clone, Debug, PartialEq)]
pub struct Video {
    pub every: NonZeroUsize,
    pub width: u32,
    pub height: u32,
}

impl Video {
    /// Frame size of [`Video::every`] (even sides, as H.264's 4:2:0 needs).
    pub const SIZE: (u32, u32) = (256, 256);

    /// Every `n`-th evaluation at [`Video::SIZE`].
    pub fn every(n: NonZeroUsize) -> Self {
        Self {
            every: n,
            width: Self::SIZE.0,
            height: Self::SIZE.1,
        }
    }

    /// Whether evaluation `index` (0 for the first) is recorded.
    pub fn records(&self, index: usize) -> bool {
        index.is_multiple_of(self.every.get())
    }
}

/// The videos' folder in a run directory.
pub(crate) const VIDEOS: &str = "videos";

/// The frames of `video` for `env`: a simulator task, and a GL backend that renders here
/// (a one-line error naming `MUJOCO_GL` otherwise).
pub(crate) fn render(env_name: &str, video: &Video) -> Result<Render, String> {
    if env::own::Own::parse(env_name).is_some() {
        return Err(format!(
            "--video: {env_name}: videos are recorded for registry tasks only (e.g. \
             --suite mt80 --task pendulum-swingup)"
        ));
    }
    env::describe(env_name)?;
    let (w, h) = (video.width, video.height);
    if w < 2 || h < 2 || !w.is_multiple_of(2) || !h.is_multiple_of(2) {
        return Err(format!(
            "--video: frames of {w}×{h}: H.264's 4:2:0 needs even sides ≥ 2"
        ));
    }
    if !env_name.contains('/') {
        return Err(format!(
            "--video: the native {env_name} has no renderer; record a simulator task (e.g. \
             --suite mt80 --task pendulum-swingup)"
        ));
    }
    let gl =
        bridge::gl_backend(&BridgeOptions::from_env()?).map_err(|e| format!("--video: {e}"))?;
    Ok(Render {
        width: video.width,
        height: video.height,
        gl,
    })
}

/// Removes the unfinished videos of a process that was killed mid-episode.
pub(crate) fn remove_partial(videos: &Path) -> Result<(), String> {
    let Ok(entries) = fs::read_dir(videos) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "partial") {
            fs::remove_file(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    Ok(())
}
