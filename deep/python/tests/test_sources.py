"""Checks for successrl_sim.sources: the observation order each source documents, action
scaling onto the simulator's bounds, and time limits counted in agent steps.

Run: python deep/python/tests/test_sources.py   (no pytest needed; exit code 1 on failure)
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

from checks import run  # noqa: E402
from successrl_sim.sources import DmControl, Gymnasium, MetaWorld, _scale  # noqa: E402


def check_pointmaze_dict_order():
    env = Gymnasium("PointMaze_MediumDense-v3", 600, 1)
    raw = gym.make("PointMaze_MediumDense-v3")
    obs, _ = raw.reset(seed=3)
    want = np.concatenate([obs["observation"], obs["achieved_goal"], obs["desired_goal"]])
    got = env.reset(3)
    assert got.dtype == np.float32 and got.shape == (8,), got
    np.testing.assert_array_equal(got, want.astype(np.float32))


def check_dmc_flat_order_and_seeding():
    env = DmControl("walker/run", 1000, 1)
    got = env.reset(5)
    flat = suite.load("walker", "run", task_kwargs={"random": 5},
                      environment_kwargs={"flat_observation": True})
    want = flat.reset().observation["observations"]
    np.testing.assert_array_equal(got, want.astype(np.float32))


def check_uneven_action_bounds():
    env = DmControl("quadruped/run", 1000, 1)
    np.testing.assert_allclose(_scale(-np.ones(12), env.low, env.high), env.low)
    np.testing.assert_allclose(_scale(np.ones(12), env.low, env.high), env.high)
    np.testing.assert_allclose(_scale(np.zeros(12), env.low, env.high), (env.low + env.high) / 2)
    assert env.low.min() == -1.0 and env.high.max() == 1.1, (env.low, env.high)
    np.testing.assert_allclose(_scale(5 * np.ones(12), env.low, env.high), env.high)


def check_dmc_time_limit_with_action_repeat():
    env = DmControl("cartpole/balance", 500, 2)  # 1000 simulator steps = dm_control's limit
    env.reset(0)
    for t in range(1, 501):
        _, r, terminated, truncated, _ = env.step(np.zeros(1))
        assert 0.0 <= r <= 2.0, r
        assert not terminated
        assert truncated == (t == 500), (t, truncated)


def check_metaworld_reset_and_limit():
    env = MetaWorld("reach", 100, 2)
    a = env.reset(9)
    b = env.reset(9)
    c = env.reset(10)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[-3:], c[-3:]), "the goal should move with the seed"
    for t in range(1, 101):
        _, r, terminated, truncated, success = env.step(np.zeros(4))
        assert 0.0 <= r <= 20.0 and not terminated and truncated == (t == 100)


def main():
    checks = [
        check_pointmaze_dict_order,
        check_dmc_flat_order_and_seeding,
        check_uneven_action_bounds,
        check_dmc_time_limit_with_action_repeat,
        check_metaworld_reset_and_limit,
    ]
    return run(checks)


if __name__ == "__main__":
    sys.exit(main())
