//! What a checkpoint holds of an agent: every learned tensor by part, and the Adam step
//! counts.

use super::Agent;
use super::graph::Capture;
use crate::params::{NamedTensor, first_non_finite, load, snapshot};

/// The parts of an agent a checkpoint holds, by prefix.
const PARTS: [&str; 7] = [
    "actor",
    "online",
    "target",
    "temperature",
    "adam.actor",
    "adam.critic",
    "adam.temperature",
];

impl Agent {
    /// Every learned tensor (`part/path`): networks, target critics, temperatures and
    /// Adam moments.
    pub fn snapshot(&self) -> Vec<NamedTensor> {
        let parts = [
            snapshot(&self.actor),
            snapshot(&self.online),
            snapshot(&self.target),
            snapshot(&self.temperature),
            self.actor_opt.snapshot(),
            self.critic_opt.snapshot(),
            self.temperature_opt.snapshot(),
        ];
        PARTS
            .iter()
            .zip(parts)
            .flat_map(|(prefix, tensors)| {
                tensors.into_iter().map(move |mut t| {
                    t.path = format!("{prefix}/{}", t.path);
                    t
                })
            })
            .collect()
    }

    /// `part/path` of the first parameter holding a NaN or an infinity, if any.
    pub fn first_non_finite_parameter(&self) -> Option<String> {
        let parts = [
            ("actor", first_non_finite(&self.actor)),
            ("online", first_non_finite(&self.online)),
            ("target", first_non_finite(&self.target)),
            ("temperature", first_non_finite(&self.temperature)),
        ];
        parts
            .into_iter()
            .find_map(|(part, path)| path.map(|p| format!("{part}/{p}")))
    }

    /// Adam step counts (actor, critic, temperature).
    pub fn adam_steps(&self) -> [u64; 3] {
        [
            self.actor_opt.steps,
            self.critic_opt.steps,
            self.temperature_opt.steps,
        ]
    }

    /// Loads a [`Agent::snapshot`] into an agent built from the same config.
    pub fn restore(
        &mut self,
        tensors: Vec<NamedTensor>,
        adam_steps: [u64; 3],
    ) -> Result<(), String> {
        let mut parts: Vec<Vec<NamedTensor>> = vec![Vec::new(); PARTS.len()];
        for mut t in tensors {
            let (prefix, rest) = t
                .path
                .split_once('/')
                .ok_or_else(|| format!("checkpoint tensor `{}` has no part prefix", t.path))?;
            let i = PARTS
                .iter()
                .position(|p| *p == prefix)
                .ok_or_else(|| format!("checkpoint tensor `{}`: unknown part", t.path))?;
            t.path = rest.to_string();
            parts[i].push(t);
        }
        // New parameter buffers: a recorded graph would update the old ones.
        self.capture = Capture::initial(&self.config);
        let named = |i: usize, e: String| format!("{}: {e}", PARTS[i]);
        self.actor = load(self.actor.clone(), &parts[0]).map_err(|e| named(0, e))?;
        self.online = load(self.online.clone(), &parts[1]).map_err(|e| named(1, e))?;
        self.target = load(self.target.clone(), &parts[2]).map_err(|e| named(2, e))?;
        self.temperature = load(self.temperature.clone(), &parts[3]).map_err(|e| named(3, e))?;
        let dev = self.device.clone();
        self.actor_opt
            .restore(adam_steps[0], &parts[4], &dev)
            .map_err(|e| named(4, e))?;
        self.critic_opt
            .restore(adam_steps[1], &parts[5], &dev)
            .map_err(|e| named(5, e))?;
        self.temperature_opt
            .restore(adam_steps[2], &parts[6], &dev)
            .map_err(|e| named(6, e))?;
        Ok(())
    }
}
