//! A user's own environment, through the same [`bridge`](super::bridge) as the registry's
//! tasks: `gymnasium:ID` (any registered gymnasium id; `--env-module` is imported first,
//! so a user's package can register its ids) or `python:MODULE:CLASS` (a `gymnasium.Env`
//! subclass built with no arguments; MODULE is a module name on `PYTHONPATH` or in the
//! working directory, or a `.py` path). The Python side is
//! `deep/python/successrl_sim/own.py`.
//!
//! The registry states each task's facts; here the child reports the dimensions and the
//! episode length (`--describe`), and the user gives what no gymnasium env declares: the
//! reward bounds `[−R₋, R₊]` (Definition 4.3), in [`EnvOptions`].

use super::bridge::{Bridge, BridgeOptions};
use super::{EnvSpec, Environment};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Read;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use successrl_tabular::reward_range::RewardRange;

/// What an own environment needs besides its name, stored in `run.json` so that a resumed
/// run rebuilds the same environment ([`EnvOptions::from_run_json`]). `Default` is none
/// (the native and registry environments take no options).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnvOptions {
    /// Imported before the environment is built (`--env-module`).
    pub env_module: Option<String>,
    /// `[lo, hi]` = `[−R₋, R₊]`, bounds on every step's reward (`--reward-range`).
    pub reward_range: Option<[f64; 2]>,
    /// Agent steps per episode where the environment declares none, or to override its
    /// own (`--episode-steps`).
    pub episode_steps: Option<usize>,
}

impl EnvOptions {
    /// Whether any option is set.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// `--reward-range LO,HI`, checked as a range (`LO < HI`, both finite).
    pub fn parse_reward_range(text: &str) -> Result<[f64; 2], String> {
        let bad = || format!("--reward-range {text}: expected LO,HI (two numbers, LO < HI)");
        let (lo, hi) = text.split_once(',').ok_or_else(bad)?;
        let lo: f64 = lo.trim().parse().map_err(|_| bad())?;
        let hi: f64 = hi.trim().parse().map_err(|_| bad())?;
        RewardRange::new(lo, hi).map_err(|e| format!("--reward-range {text}: {e}"))?;
        Ok([lo, hi])
    }

    /// Adds the options to a run's `run.json` object (keys `env_module`, `reward_range`,
    /// `episode_steps`; null where unset).
    pub fn write_run_json(&self, run: &mut serde_json::Value) {
        if let (Some(run), serde_json::Value::Object(keys)) =
            (run.as_object_mut(), serde_json::json!(self))
        {
            run.extend(keys);
        }
    }

    /// The options a run was started with, from its `run.json` (absent keys are unset:
    /// runs written before these keys existed). Errors name the key; the caller names
    /// the file.
    pub fn from_run_json(run: &serde_json::Value) -> Result<Self, String> {
        let field = |key: &str| run.get(key).cloned().unwrap_or(serde_json::Value::Null);
        let bad = |key: &str, e: serde_json::Error| format!("{key}: {e}");
        let options = Self {
            env_module: serde_json::from_value(field("env_module"))
                .map_err(|e| bad("env_module", e))?,
            reward_range: serde_json::from_value(field("reward_range"))
                .map_err(|e| bad("reward_range", e))?,
            episode_steps: serde_json::from_value(field("episode_steps"))
                .map_err(|e| bad("episode_steps", e))?,
        };
        if let Some([lo, hi]) = options.reward_range {
            RewardRange::new(lo, hi).map_err(|e| format!("reward_range: {e}"))?;
        }
        Ok(options)
    }
}

/// The two forms of an own environment's name.
#[derive(Clone, Debug, PartialEq)]
pub enum Own {
    /// `gymnasium:ID`.
    Gymnasium(String),
    /// `python:MODULE:CLASS`.
    Python(String),
}

impl Own {
    /// `Some` for a name of either form (an error for an empty id), `None` otherwise.
    pub fn parse(name: &str) -> Option<Result<Self, String>> {
        let empty = |form: &str| format!("--env {name}: expected {form}");
        if let Some(id) = name.strip_prefix("gymnasium:") {
            return Some(match id.is_empty() {
                true => Err(empty("gymnasium:ID")),
                false => Ok(Self::Gymnasium(id.into())),
            });
        }
        let rest = name.strip_prefix("python:")?;
        Some(match rest.rsplit_once(':') {
            Some((module, class)) if !module.is_empty() && !class.is_empty() => {
                Ok(Self::Python(rest.into()))
            }
            _ => Err(empty("python:MODULE:CLASS")),
        })
    }

    /// The server flags that build it (`--episode-steps 0`: the env's own length).
    fn server_args(&self, options: &EnvOptions) -> Vec<String> {
        let (source, name) = match self {
            Self::Gymnasium(id) => ("own-gymnasium", id),
            Self::Python(path) => ("own-python", path),
        };
        let mut args = vec![
            "--source".into(),
            source.into(),
            "--name".into(),
            name.clone(),
            "--episode-steps".into(),
            options.episode_steps.unwrap_or(0).to_string(),
        ];
        if let Some(module) = &options.env_module {
            args.extend(["--env-module".into(), module.clone()]);
        }
        args
    }
}

/// Why Ps⁺ (and the runner's reward check) cannot go without bounds.
fn no_range(name: &str) -> String {
    format!(
        "{name}: give --reward-range LO,HI, bounds [−R₋, R₊] on every step's reward: the \
         success construction of Ps⁺ (Definition 4.3) ends an episode in success with \
         probability (R₋ + r)/(R₋ + R₊), a probability only when r lies in the bounds, and a \
         gymnasium environment does not declare them (a reward outside stops the run unless \
         train.clip_rewards = true)"
    )
}

/// The child's answer to `--describe`.
#[derive(Deserialize)]
struct Facts {
    obs_dim: Option<usize>,
    action_dim: Option<usize>,
    max_episode_steps: Option<usize>,
    error: Option<String>,
}

/// Described environments of this process: train builds one per evaluation slot, and
/// each description is a Python start.
static DESCRIBED: Mutex<Option<HashMap<String, EnvSpec>>> = Mutex::new(None);

/// The facts of an own environment: dimensions and episode length from a `--describe`
/// child, the reward range from `options`. Refusals are one line.
pub fn describe(name: &str, own: &Own, options: &EnvOptions) -> Result<EnvSpec, String> {
    let [lo, hi] = options.reward_range.ok_or_else(|| no_range(name))?;
    let reward_range = RewardRange::new(lo, hi).map_err(|e| format!("{name}: {e}"))?;
    if options.episode_steps == Some(0) {
        return Err(format!("{name}: --episode-steps must be at least 1"));
    }
    let key = format!("{name}\n{}", serde_json::json!(options));
    if let Some(spec) = DESCRIBED
        .lock()
        .expect("described envs")
        .get_or_insert_with(HashMap::new)
        .get(&key)
    {
        return Ok(spec.clone());
    }
    let bridge = BridgeOptions::from_env()?;
    let mut child = crate::stop_request::shield(&mut Command::new(&bridge.python))
        .args(["-m", "successrl_sim", "--describe"])
        .args(own.server_args(options))
        .env("PYTHONPATH", bridge.python_path())
        .env("MUJOCO_GL", "disable")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("{name}: cannot start {}: {e}", bridge.python.display()))?;
    let mut stderr = child.stderr.take().expect("piped stderr");
    let mut stdout = child.stdout.take().expect("piped stdout");
    let err = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let out = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stdout.read_to_string(&mut text);
        text
    });
    let deadline = Instant::now() + bridge.start_timeout;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if Instant::now() > deadline => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!(
                    "{name}: building the environment took over {:.0} s",
                    bridge.start_timeout.as_secs_f64()
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(format!("{name}: {e}")),
        }
    };
    let text = out.join().unwrap_or_default();
    let line = text.lines().last().unwrap_or("");
    let facts: Facts = serde_json::from_str(line).map_err(|_| {
        let tail = err.join().unwrap_or_default();
        let last = tail.lines().rev().find(|l| !l.trim().is_empty());
        format!(
            "{name}: the simulator child ended with {status} without describing the \
             environment ({})",
            last.unwrap_or("no output").trim()
        )
    })?;
    if let Some(e) = facts.error {
        return Err(format!("{name}: {e}"));
    }
    let (Some(obs_dim), Some(action_dim), Some(max_episode_steps)) =
        (facts.obs_dim, facts.action_dim, facts.max_episode_steps)
    else {
        return Err(format!(
            "{name}: the simulator child's description is incomplete"
        ));
    };
    let spec = EnvSpec {
        name: name.into(),
        obs_dim,
        action_dim,
        reward_range,
        max_episode_steps,
        reports_success: false,
    };
    DESCRIBED
        .lock()
        .expect("described envs")
        .get_or_insert_with(HashMap::new)
        .insert(key, spec.clone());
    Ok(spec)
}

/// Starts an own environment in a bridge child.
pub fn make(name: &str, own: &Own, options: &EnvOptions) -> Result<Box<dyn Environment>, String> {
    let spec = describe(name, own, options)?;
    let bridge = BridgeOptions::from_env()?;
    Ok(Box::new(Bridge::spawn(
        spec,
        &own.server_args(options),
        "its description",
        &bridge,
    )?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_of_both_forms_parse() {
        assert_eq!(
            Own::parse("gymnasium:Pendulum-v1"),
            Some(Ok(Own::Gymnasium("Pendulum-v1".into())))
        );
        assert_eq!(
            Own::parse("python:pkg.mod:Point"),
            Some(Ok(Own::Python("pkg.mod:Point".into())))
        );
        assert_eq!(
            Own::parse("python:./envs/point.py:Point"),
            Some(Ok(Own::Python("./envs/point.py:Point".into())))
        );
        assert!(Own::parse("python:mod").unwrap().is_err());
        assert!(Own::parse("python:mod:").unwrap().is_err());
        assert!(Own::parse("gymnasium:").unwrap().is_err());
        assert_eq!(Own::parse("pendulum"), None);
        assert_eq!(Own::parse("d4rl/hopper"), None);
    }

    #[test]
    fn reward_ranges_are_checked() {
        assert_eq!(EnvOptions::parse_reward_range("-1,0"), Ok([-1.0, 0.0]));
        assert_eq!(EnvOptions::parse_reward_range(" -2.5 , 3"), Ok([-2.5, 3.0]));
        for bad in ["1,1", "2,1", "x,1", "1", "-inf,0", "1,2,3"] {
            let e = EnvOptions::parse_reward_range(bad).unwrap_err();
            assert!(e.starts_with(&format!("--reward-range {bad}:")), "{e}");
        }
    }

    #[test]
    fn options_round_trip_through_run_json() {
        let options = EnvOptions {
            env_module: Some("my_envs".into()),
            reward_range: Some([-1.0, 0.0]),
            episode_steps: Some(20),
        };
        let mut run = serde_json::json!({ "env": "gymnasium:Point-v0", "seed": 3 });
        options.write_run_json(&mut run);
        assert_eq!(run["env_module"], "my_envs");
        assert_eq!(run["seed"], 3);
        assert_eq!(EnvOptions::from_run_json(&run), Ok(options));
        // An older run.json (no keys) or nulls: no options.
        let old = serde_json::json!({ "env": "pendulum", "seed": 0 });
        assert_eq!(EnvOptions::from_run_json(&old), Ok(EnvOptions::default()));
        let mut none = old.clone();
        EnvOptions::default().write_run_json(&mut none);
        assert!(none["reward_range"].is_null() && none["env_module"].is_null());
        assert_eq!(EnvOptions::from_run_json(&none), Ok(EnvOptions::default()));
        let bad = serde_json::json!({ "reward_range": [1.0, 0.0] });
        assert!(
            EnvOptions::from_run_json(&bad)
                .unwrap_err()
                .contains("reward_range")
        );
        let bad = serde_json::json!({ "env_module": 3 });
        assert!(
            EnvOptions::from_run_json(&bad)
                .unwrap_err()
                .contains("env_module")
        );
    }

    /// Ps⁺ needs the bounds: refused before any Python starts.
    #[test]
    fn no_reward_range_is_refused_with_the_reason() {
        let own = Own::parse("gymnasium:Point-v0").unwrap().unwrap();
        let e = describe("gymnasium:Point-v0", &own, &EnvOptions::default()).unwrap_err();
        assert!(
            e.contains("--reward-range") && e.contains("Definition 4.3"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
}
