"""Checks for successrl_sim.sources: the observation order each source documents, action
scaling onto the simulator's bounds, time limits counted in agent steps, and the D4RL
episode length and reward the d4rl suite's Adroit tasks are served with.

Run: python deep/python/tests/test_sources.py   (no pytest needed; exit code 1 on failure)
"""

import os
import sys
import tomllib

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

from checks import run  # noqa: E402
from successrl_sim.sources import (  # noqa: E402
    D4RL_REWARDS,
    DmControl,
    Gymnasium,
    MetaWorld,
    _scale,
)

REGISTRY = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../src/env/tasks.toml")


def d4rl_task(name):
    with open(REGISTRY, "rb") as f:
        tasks = tomllib.load(f)["suites"]["d4rl"]["tasks"]
    return next(t for t in tasks if t["name"] == name)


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


def check_pen_truncates_at_d4rls_100_steps():
    # D4RL registers pen-*-v0 with max_episode_steps=100 (gymnasium-robotics: 200).
    task = d4rl_task("pen")
    assert task["episode_steps"] == 100, task
    env = Gymnasium(task["id"], task["episode_steps"], 1)
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        env.reset(seed)
        for t in range(1, 101):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_dim))
            assert not terminated and truncated == (t == 100), (seed, t, truncated)


def d4rl_hammer_reward(model, data):
    """D4RL's HammerEnvV0.step reward (d4rl/hand_manipulation_suite/hammer_v0.py), with
    the ids looked up here by name rather than taken from the env or the bridge."""
    def site(name):
        return data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)]

    obj_pos = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "Object")]
    palm_pos, tool_pos = site("S_grasp"), site("tool")
    target_pos, goal_pos = site("S_target"), site("nail_goal")
    reward = -0.1 * np.linalg.norm(palm_pos - obj_pos)
    reward -= np.linalg.norm(tool_pos - target_pos)
    reward -= 10 * np.linalg.norm(target_pos - goal_pos)
    reward -= 1e-2 * np.linalg.norm(data.qvel.ravel())
    if obj_pos[2] > 0.04 and tool_pos[2] > 0.04:
        reward += 2
    if np.linalg.norm(target_pos - goal_pos) < 0.020:
        reward += 25
    if np.linalg.norm(target_pos - goal_pos) < 0.010:
        reward += 75
    return reward, np.linalg.norm(palm_pos - obj_pos)


def check_hammer_reward_is_d4rls():
    task = d4rl_task("hammer")
    assert task["id"] in D4RL_REWARDS and "D4RL's hammer_v0" in task["reward_source"], task
    env = Gymnasium(task["id"], task["episode_steps"], 1)
    # The package's own env in lockstep: same seed and actions, so the same states.
    raw = gym.make(task["id"], max_episode_steps=task["episode_steps"])
    model, data = raw.unwrapped.model, raw.unwrapped.data
    rng = np.random.default_rng(4)
    for seed in (0, 1):
        obs = env.reset(seed)
        raw_obs, _ = raw.reset(seed=seed)
        np.testing.assert_array_equal(obs, raw_obs.astype(np.float32))
        for t in range(1, task["episode_steps"] + 1):
            # Seed 0 random actions, seed 1 bang-bang ones.
            a = rng.uniform(-1, 1, env.action_dim)
            if seed == 1:
                a = np.sign(a)
            obs, r, terminated, truncated, success = env.step(a)
            raw_obs, raw_r, _, _, info = raw.step(_scale(a, env.low, env.high))
            np.testing.assert_array_equal(obs, raw_obs.astype(np.float32))
            np.testing.assert_array_equal(env.env.unwrapped.data.qpos, data.qpos)
            want, palm_obj = d4rl_hammer_reward(model, data)
            assert abs(r - want) < 1e-9, (seed, t, r, want)
            # gymnasium-robotics 1.4.2 adds +0.1‖palm − obj‖ where D4RL subtracts it.
            assert palm_obj > 0 and abs((r - raw_r) + 0.2 * palm_obj) < 1e-9, (seed, t, r, raw_r)
            assert success == bool(info["success"]) and not terminated
            assert task["reward"][0] <= r <= task["reward"][1], (seed, t, r)
            assert truncated == (t == task["episode_steps"])


def main():
    checks = [
        check_pointmaze_dict_order,
        check_dmc_flat_order_and_seeding,
        check_uneven_action_bounds,
        check_dmc_time_limit_with_action_repeat,
        check_metaworld_reset_and_limit,
        check_pen_truncates_at_d4rls_100_steps,
        check_hammer_reward_is_d4rls,
    ]
    return run(checks)


if __name__ == "__main__":
    sys.exit(main())
