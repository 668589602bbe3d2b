"""A user's own environment, served like the registry's tasks.

Two forms (the Rust side parses them in `deep/src/env/own.rs`):

* ``gymnasium:ID``: any registered gymnasium id; ``--env-module MODULE`` is imported
  first so that a user's package can run its ``gymnasium.register`` calls.
* ``python:MODULE:CLASS``: a ``gymnasium.Env`` subclass built with no arguments.

MODULE is a module name (found through ``PYTHONPATH`` or the working directory) or a
path to a ``.py`` file. The runner needs what every task of the registry states: a flat
``Box`` observation, a bounded ``Box`` action space (actions arrive in [-1, 1] and are
scaled to its bounds here) and a known episode length (the id's ``max_episode_steps``, or
``--episode-steps``). Anything else is refused with one line (:class:`Refused`).
"""

import importlib
import importlib.util
import os
import sys

import numpy as np

from .sources import _scale


class Refused(Exception):
    """An environment the runner cannot train on; the message is one line."""


def import_module(module):
    """Imports a module by name, or a ``.py`` file by path."""
    if module.endswith(".py") or os.sep in module:
        path = os.path.abspath(module)
        if not os.path.isfile(path):
            raise Refused(f"module file {module} does not exist")
        name = os.path.splitext(os.path.basename(path))[0]
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise Refused(f"cannot import module {module!r} ({e}; is it on PYTHONPATH?)") from e


def one_line(e):
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def build(kind, name, episode_steps, env_module=None):
    """The gymnasium env of ``kind`` (``gymnasium`` or ``python``) and its episode length
    (``episode_steps`` if > 0, else the env's own)."""
    import gymnasium as gym

    if env_module:
        import_module(env_module)
    if kind == "gymnasium":
        try:
            if episode_steps > 0:
                env = gym.make(name, max_episode_steps=episode_steps)
            else:
                env = gym.make(name)
        except gym.error.Error as e:
            raise Refused(one_line(e)) from e
        limit = episode_steps if episode_steps > 0 else env.spec.max_episode_steps
    elif kind == "python":
        module, _, cls_name = name.rpartition(":")
        if not module or not cls_name:
            raise Refused(f"python:{name}: expected python:MODULE:CLASS")
        cls = getattr(import_module(module), cls_name, None)
        if cls is None:
            raise Refused(f"module {module} has no class {cls_name}")
        env = cls()
        if not isinstance(env, gym.Env):
            raise Refused(f"{module}:{cls_name} is not a gymnasium.Env")
        spec = getattr(env, "spec", None)
        own = spec.max_episode_steps if spec is not None else None
        limit = episode_steps if episode_steps > 0 else own
    else:
        raise Refused(f"unknown own-environment kind {kind!r}")
    if not limit:
        raise Refused(
            "the environment declares no episode length (no max_episode_steps in its "
            "gymnasium spec): give --episode-steps N"
        )
    obs, act = env.observation_space, env.action_space
    if not isinstance(act, gym.spaces.Box):
        raise Refused(
            f"the action space is {type(act).__name__}, not a Box: the agent acts in "
            "continuous [-1, 1]^A"
        )
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise Refused("the action space is unbounded: actions in [-1, 1] are scaled to its bounds")
    if act.shape is None or len(act.shape) != 1:
        raise Refused(f"the action space has shape {act.shape}, not a flat vector")
    if not isinstance(obs, gym.spaces.Box) or obs.shape is None or len(obs.shape) != 1:
        raise Refused(
            f"the observation space is {obs}, not a flat Box (the agent's networks take "
            "vectors)"
        )
    return env, int(limit)


class Own:
    """The bridge's interface (``obs_dim``, ``action_dim``, ``reset``, ``step``) on a
    user's env: actions scaled from [-1, 1], the episode cut after ``limit`` agent steps
    (a truncation, as for the registry's tasks)."""

    def __init__(self, kind, name, episode_steps, env_module=None):
        self.env, self.limit = build(kind, name, episode_steps, env_module)
        self.low = self.env.action_space.low.astype(np.float64)
        self.high = self.env.action_space.high.astype(np.float64)
        self.action_dim = int(self.low.size)
        self.obs_dim = int(np.prod(self.env.observation_space.shape))

    def describe(self):
        return {
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "max_episode_steps": self.limit,
        }

    def reset(self, seed):
        self.t = 0
        obs, _ = self.env.reset(seed=int(seed % 2**32))
        return np.asarray(obs, dtype=np.float32).ravel()

    def step(self, action):
        obs, r, terminated, truncated, _ = self.env.step(_scale(action, self.low, self.high))
        self.t += 1
        truncated = (truncated or self.t >= self.limit) and not terminated
        return np.asarray(obs, dtype=np.float32).ravel(), float(r), bool(terminated), truncated, False
