"""Checks for successrl_sim.own, a user's own environment: actions scaled from [-1, 1]
onto uneven Box bounds, the episode cut at the TimeLimit or at --episode-steps (a
truncation), and the one-line refusals (Discrete actions, unbounded actions, image
observations, no episode length, unknown id).

Run: python deep/python/tests/test_own.py   (no pytest needed; exit code 1 on failure)
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from checks import run  # noqa: E402
from successrl_sim.own import Own, Refused  # noqa: E402


class Echo(gym.Env):
    """Observes the last (scaled) action; reward -1 per step."""

    observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
    action_space = gym.spaces.Box(
        np.array([0.0, -4.0], np.float32), np.array([2.0, 0.0], np.float32), dtype=np.float32
    )

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.asarray(action, np.float32), -1.0, False, False, {}


class Disc(Echo):
    action_space = gym.spaces.Discrete(3)


class Unbounded(Echo):
    action_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)


class Image(Echo):
    observation_space = gym.spaces.Box(0, 255, (4, 4, 3), np.uint8)


sys.modules["own_test_envs"] = sys.modules[__name__]
gym.register("OwnEcho-v0", entry_point=Echo, max_episode_steps=7)


def check_scaling_and_the_time_limit():
    env = Own("gymnasium", "OwnEcho-v0", 0)
    assert env.describe() == {"obs_dim": 2, "action_dim": 2, "max_episode_steps": 7}
    env.reset(3)
    obs, r, term, trunc, _ = env.step(np.array([-1.0, 1.0], np.float32))
    assert np.allclose(obs, [0.0, 0.0]) and r == -1.0 and not term and not trunc, obs
    obs, *_ = env.step(np.array([1.0, -1.0], np.float32))
    assert np.allclose(obs, [2.0, -4.0]), obs
    ends = [env.step(np.zeros(2))[3] for _ in range(5)]
    assert ends == [False] * 4 + [True], ends
    short = Own("gymnasium", "OwnEcho-v0", 3)
    short.reset(0)
    assert [short.step(np.zeros(2))[3] for _ in range(3)] == [False, False, True]


def check_a_class_needs_an_episode_length():
    try:
        Own("python", "own_test_envs:Echo", 0)
        raise AssertionError("no length accepted")
    except Refused as e:
        assert "--episode-steps" in str(e), e
    assert Own("python", "own_test_envs:Echo", 5).limit == 5


def check_refusals_are_one_line():
    cases = {
        "own_test_envs:Disc": "Discrete, not a Box",
        "own_test_envs:Unbounded": "unbounded",
        "own_test_envs:Image": "not a flat Box",
        "own_test_envs:Missing": "has no class Missing",
        "no_such_module_here:X": "cannot import module",
    }
    for name, fragment in cases.items():
        try:
            Own("python", name, 5)
            raise AssertionError(f"{name} accepted")
        except Refused as e:
            assert fragment in str(e) and "\n" not in str(e), (name, e)
    try:
        Own("gymnasium", "NoSuchOwnEnv-v0", 0)
        raise AssertionError("unknown id accepted")
    except Refused as e:
        assert "NoSuchOwnEnv" in str(e) and "\n" not in str(e), e


def main():
    return run(
        [
            check_scaling_and_the_time_limit,
            check_a_class_needs_an_episode_length,
            check_refusals_are_one_line,
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
