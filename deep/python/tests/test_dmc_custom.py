"""Checks for successrl_sim.dmc_custom (the 11 TD-MPC2 DMC tasks dm_control lacks).

Run: python deep/python/tests/test_dmc_custom.py   (no pytest needed; exit code 1 on failure)
"""

from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

from checks import run  # noqa: E402
from successrl_sim.dmc_custom import CUSTOM_TASKS, load  # noqa: E402

EXPECTED_TASKS = (
    "walker-walk-backwards",
    "walker-run-backwards",
    "cheetah-run-backwards",
    "cheetah-run-front",
    "cheetah-run-back",
    "cheetah-jump",
    "hopper-hop-backwards",
    "reacher-three-easy",
    "reacher-three-hard",
    "cup-spin",
    "pendulum-spin",
)

# domain -> (observation shapes in order, action size, control timestep, default time limit,
#            dm_control task with the same observation layout or None)
DOMAINS = {
    "walker": ((("orientations", (14,)), ("height", ()), ("velocity", (9,))), 6, 0.025, 25.0, ("walker", "walk")),
    "cheetah": ((("position", (8,)), ("velocity", (9,))), 6, 0.01, 10.0, ("cheetah", "run")),
    "hopper": ((("position", (6,)), ("velocity", (7,)), ("touch", (2,))), 4, 0.02, 20.0, ("hopper", "hop")),
    # three hinge joints: qpos 3, finger-to-target xy 2, qvel 3
    "reacher": ((("position", (3,)), ("to_target", (2,)), ("velocity", (3,))), 3, 0.02, 20.0, None),
    "cup": ((("position", (4,)), ("velocity", (4,))), 2, 0.02, 20.0, ("ball_in_cup", "catch")),
    "pendulum": ((("orientation", (2,)), ("velocity", (1,))), 1, 0.02, 20.0, ("pendulum", "swingup")),
}

N_STEPS = 50


def domain_of(name: str) -> str:
    return name.split("-", 1)[0]


def random_actions(env, n: int, seed: int) -> np.ndarray:
    spec = env.action_spec()
    rng = np.random.default_rng(seed)
    return rng.uniform(spec.minimum, spec.maximum, size=(n,) + spec.shape)


def rollout(env, actions):
    first = env.reset()
    rewards = [env.step(a).reward for a in actions]
    return first, np.asarray(rewards, dtype=float)


def flat(obs) -> np.ndarray:
    return np.concatenate([np.asarray(v, dtype=float).ravel() for v in obs.values()])


def reward_with_state(env, qpos=None, qvel=None, model_edit=None) -> float:
    """Reward of `env`'s task for a state set by hand (after a reset)."""
    physics = env.physics
    with physics.reset_context():
        if qpos is not None:
            for key, value in qpos.items():
                physics.named.data.qpos[key] = value
        if qvel is not None:
            for key, value in qvel.items():
                physics.named.data.qvel[key] = value
        if model_edit is not None:
            model_edit(physics)
    return float(env.task.get_reward(physics))


def zeroed(env):
    """Resets `env` and returns it with all joint positions and velocities at zero."""
    env.reset()
    with env.physics.reset_context():
        env.physics.data.qpos[:] = 0
        env.physics.data.qvel[:] = 0
    return env


def close(a: float, b: float, tol: float = 1e-6) -> bool:
    return abs(a - b) <= tol


# ----------------------------------------------------------------- generic checks


def check_task_list():
    assert CUSTOM_TASKS == EXPECTED_TASKS, CUSTOM_TASKS
    try:
        load("walker-moonwalk", 0)
    except ValueError as err:
        assert "walker-moonwalk" in str(err), str(err)
    else:
        raise AssertionError("unknown task name did not raise ValueError")


def check_generic(name: str):
    shapes, n_action, dt, default_limit, reference = DOMAINS[domain_of(name)]

    env_a, env_b, env_c = load(name, 7), load(name, 7), load(name, 8)

    # specs
    spec = env_a.observation_spec()
    got = tuple((k, tuple(v.shape)) for k, v in spec.items())
    assert got == shapes, f"{name}: observation spec {got} != {shapes}"
    if reference is not None:
        ref = suite.load(*reference, task_kwargs={"random": 0}).observation_spec()
        ref_layout = tuple((k, tuple(v.shape)) for k, v in ref.items())
        assert got == ref_layout, f"{name}: layout {got} differs from dm_control {reference}: {ref_layout}"
    assert env_a.action_spec().shape == (n_action,), env_a.action_spec()
    assert close(env_a.control_timestep(), dt), (name, env_a.control_timestep())

    # determinism and reward range
    actions = random_actions(env_a, N_STEPS, seed=1234)
    first_a, rew_a = rollout(env_a, actions)
    first_b, rew_b = rollout(env_b, actions)
    first_c, _ = rollout(env_c, actions)
    assert first_a.first() and first_a.reward is None
    assert tuple(first_a.observation) == tuple(k for k, _ in shapes), list(first_a.observation)
    for key, shape in shapes:
        assert np.shape(first_a.observation[key]) == shape, (name, key, np.shape(first_a.observation[key]))
    assert np.array_equal(flat(first_a.observation), flat(first_b.observation)), f"{name}: same seed, other obs"
    assert not np.array_equal(flat(first_a.observation), flat(first_c.observation)), f"{name}: seeds 7, 8 agree"
    assert np.array_equal(rew_a, rew_b), f"{name}: same seed, other rewards"
    assert np.all(np.isfinite(rew_a)), f"{name}: non-finite reward {rew_a}"
    assert np.all((rew_a >= 0) & (rew_a <= 1)), f"{name}: reward outside [0, 1]: {rew_a.min()} {rew_a.max()}"

    # the episode ends at the default time limit (1000 control steps for all of these) ...
    steps, last_rewards = N_STEPS, []
    while True:
        ts = env_a.step(actions[steps % N_STEPS])
        steps += 1
        last_rewards.append(ts.reward)
        if ts.last():
            break
        assert steps < 5000, f"{name}: no episode end"
    assert steps == round(default_limit / dt) == 1000, f"{name}: episode of {steps} steps"
    assert ts.discount == 1.0, f"{name}: time-limit end should not be terminal (discount {ts.discount})"
    last_rewards = np.asarray(last_rewards, dtype=float)
    assert np.all(np.isfinite(last_rewards)) and np.all((last_rewards >= 0) & (last_rewards <= 1)), name
    assert env_a.reset().first()

    # ... and at a given one
    short = load(name, 0, time_limit=1.0)
    short.reset()
    n = 0
    while not short.step(np.zeros(n_action)).last():
        n += 1
    assert n + 1 == round(1.0 / dt), f"{name}: 1 s episode of {n + 1} steps"


# --------------------------------------------------------- reward-definition checks


def check_walker():
    for name, speed in (("walker-walk-backwards", 1.0), ("walker-run-backwards", 8.0)):
        env = zeroed(load(name, 0))  # upright, torso at 1.3 m > stand height 1.2
        back = reward_with_state(env, qvel={"rootx": -speed})
        fore = reward_with_state(env, qvel={"rootx": +speed})
        rest = reward_with_state(env, qvel={"rootx": 0.0})
        half = reward_with_state(env, qvel={"rootx": -speed / 2})  # at the margin: move term 0.5
        assert close(back, 1.0), (name, back)
        assert close(fore, 1 / 6) and close(rest, 1 / 6), (name, fore, rest)
        assert close(half, (5 * 0.5 + 1) / 6), (name, half)
        assert back > half > fore
        lying = reward_with_state(env, qpos={"rootz": -1.1, "rooty": math.pi / 2}, qvel={"rootx": -speed})
        assert lying < 0.6, (name, lying)
        # dm_control's forward run rewards the opposite direction
        ref = zeroed(suite.load("walker", "run", task_kwargs={"random": 0}))
        assert close(reward_with_state(ref, qvel={"rootx": 8.0}), 1.0)
        assert reward_with_state(ref, qvel={"rootx": -8.0}) < 0.2
    floor = load("walker-run-backwards", 0).physics.named.model.geom_size["floor"]
    assert np.allclose(floor, [500, 0.8, 0.2]), floor


def check_cheetah_run_backwards():
    env = load("cheetah-run-backwards", 0)
    env.reset()
    assert close(reward_with_state(env, qvel={"rootx": -8.0}), 1.0)
    assert close(reward_with_state(env, qvel={"rootx": -12.0}), 1.0)
    assert close(reward_with_state(env, qvel={"rootx": -4.0}), 0.5)
    assert close(reward_with_state(env, qvel={"rootx": 8.0}), 0.0)
    assert close(reward_with_state(env, qvel={"rootx": 0.0}), 0.0)
    ground = load("cheetah-run-backwards", 0).physics.named.model.geom_size["ground"]
    assert np.allclose(ground, [200, 0.8, 0.5]), ground


def raised(z):
    """Cheetah height credit: gaussian tolerance, bound 1.2 m, margin 0.6, value 0.1 at the margin."""
    d = max(0.0, 1.2 - z) / 0.6
    return math.exp(-0.5 * (d * math.sqrt(-2 * math.log(0.1))) ** 2)


def check_cheetah_run_one_foot():
    front, back = zeroed(load("cheetah-run-front", 0)), zeroed(load("cheetah-run-back", 0))
    # Whole cheetah 2 m up, running at 6 m/s: both tasks are satisfied.
    for env in (front, back):
        assert close(reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": 6.0}), 1.0)
        assert close(reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": 3.0}), (5 * 0.5 + 1) / 6)
        assert close(reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": -6.0}), 1 / 6)
    # Pitched nose-down (+y rotation tilts +x downwards): back foot up, front foot down.
    nose_down = {"rootz": 0.5, "rooty": math.pi / 2}
    assert front.physics is not back.physics
    f_nd = reward_with_state(front, qpos=nose_down, qvel={"rootx": 6.0})
    b_nd = reward_with_state(back, qpos=nose_down, qvel={"rootx": 6.0})
    assert front.physics.named.data.xpos["bfoot", "z"] > front.physics.named.data.xpos["ffoot", "z"]
    assert f_nd > 0.5 and f_nd > b_nd + 0.3, (f_nd, b_nd)
    z = front.physics.named.data.xpos
    for got, foot in ((f_nd, "bfoot"), (b_nd, "ffoot")):
        want = (3 * raised(z[foot, "z"]) + 2 * raised(z["torso", "z"])) / 5  # speed term is 1 at 6 m/s
        assert close(got, want), (foot, got, want)
    nose_up = {"rootz": 0.5, "rooty": -math.pi / 2}
    f_nu = reward_with_state(front, qpos=nose_up, qvel={"rootx": 6.0})
    b_nu = reward_with_state(back, qpos=nose_up, qvel={"rootx": 6.0})
    assert b_nu > 0.5 and b_nu > f_nu + 0.3, (f_nu, b_nu)
    # Standing normally on the ground at speed: nothing raised, little reward.
    front.reset()
    assert reward_with_state(front, qvel={"rootx": 6.0}) < 0.2


def check_cheetah_jump():
    env = zeroed(load("cheetah-jump", 0))
    high = reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": 0.0})
    high_drift = reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": 2.0})
    high_inside = reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": -0.4})  # |v| <= 0.5 is free
    high_slow = reward_with_state(env, qpos={"rootz": 2.0}, qvel={"rootx": 0.75})
    assert close(high, 1.0), high
    assert close(high_drift, 5 / 6), high_drift
    assert close(high_inside, 1.0), high_inside
    assert close(high_slow, (5 + 0.5) / 6), high_slow
    # Pitched (one end up): the two "stand on one end" terms differ; jump is their mean.
    for pitch in (math.pi / 2, -math.pi / 2):
        got = reward_with_state(env, qpos={"rootz": 0.5, "rooty": pitch}, qvel={"rootx": 0.0})
        z = env.physics.named.data.xpos
        stand_on_front = (5 * raised((z["torso", "z"] + z["bfoot", "z"]) / 2) + 1) / 6
        stand_on_back = (5 * raised((z["torso", "z"] + z["ffoot", "z"]) / 2) + 1) / 6
        assert abs(stand_on_front - stand_on_back) > 0.1, (stand_on_front, stand_on_back)
        assert close(got, (stand_on_front + stand_on_back) / 2), (pitch, got, stand_on_front, stand_on_back)
    env.reset()  # settled on the ground
    low = reward_with_state(env, qvel={"rootx": 0.0})
    assert low < 0.3, low


def check_hopper():
    env = zeroed(load("hopper-hop-backwards", 0))  # upright: torso-foot height ~0.97
    assert 0.6 < env.physics.height() < 2
    assert close(reward_with_state(env, qvel={"rootx": -1.0}), 1.0)
    assert close(reward_with_state(env, qvel={"rootx": -3.0}), 1.0)
    assert close(reward_with_state(env, qvel={"rootx": -0.5}), 0.5)  # at the 0.5 m/s margin
    assert close(reward_with_state(env, qvel={"rootx": -0.75}), 0.75)
    assert close(reward_with_state(env, qvel={"rootx": 1.0}), 0.0)
    assert close(reward_with_state(env, qvel={"rootx": 0.0}), 0.0)
    # upside down: torso below foot, no standing credit
    assert close(reward_with_state(env, qpos={"rooty": math.pi}, qvel={"rootx": -1.0}), 0.0)


def check_reacher():
    for name, target in (("reacher-three-easy", 0.05), ("reacher-three-hard", 0.015)):
        env = zeroed(load(name, 0))
        physics = env.physics
        model = physics.named.model
        assert physics.model.nq == 3 and physics.model.nu == 3
        assert close(model.geom_size["target", 0], target)
        # geometry: two 0.09 links and the hand joint -> finger 0.09; reach 0.27
        assert np.allclose(physics.named.data.geom_xpos["finger"], [0.27, 0, 0.01]), physics.named.data.geom_xpos["finger"]
        assert not model.jnt_limited["shoulder0"]
        for joint in ("shoulder1", "wrist"):
            assert model.jnt_limited[joint] and np.allclose(model.jnt_range[joint], np.deg2rad([-80, 80]))
        assert np.allclose(model.geom_size["hand", :2], [0.01, 0.05])  # 0.1 long capsule
        finger = physics.named.data.geom_xpos["finger", :2].copy()

        def target_at(offset):
            def edit(p):
                p.named.model.geom_pos["target", "x"] = finger[0] + offset
                p.named.model.geom_pos["target", "y"] = finger[1]
            return edit

        at_easy_edge = reward_with_state(env, model_edit=target_at(0.04))  # inside 0.06, outside 0.025
        near = reward_with_state(env, model_edit=target_at(0.02))
        far = reward_with_state(env, model_edit=target_at(0.1))
        assert close(near, 1.0) and close(far, 0.0), (name, near, far)
        assert close(at_easy_edge, 1.0 if target == 0.05 else 0.0), (name, at_easy_edge)
        obs = env.task.get_observation(physics)
        assert np.allclose(obs["to_target"], [0.1, 0.0])  # target minus finger, as last set
    # the target is sampled at radius 0.05..0.20
    env = load("reacher-three-easy", 3)
    for _ in range(20):
        env.reset()
        r = np.linalg.norm(env.physics.named.model.geom_pos["target", :2])
        assert 0.05 <= r <= 0.20, r


def check_cup():
    env = load("cup-spin", 0)
    env.reset()
    physics = env.physics
    # ball resting in the cup (target centre at world z 0.55; ball body origin z 0.2)
    inside = reward_with_state(env, qpos={"cup_x": 0, "cup_z": 0, "ball_x": 0.0, "ball_z": 0.35},
                               qvel={"ball_x": 0.0, "ball_z": 0.0, "cup_x": 0, "cup_z": 0})
    assert physics.in_target() == 1.0 and close(inside, 0.0), inside
    inside_fast = reward_with_state(env, qpos={"ball_x": 0.0, "ball_z": 0.35}, qvel={"ball_x": 8.0})
    assert close(inside_fast, 0.0), inside_fast
    # ball hanging on the string below the cup
    below = {"ball_x": 0.0, "ball_z": 0.6 - 0.108 - 0.3 - 0.2}
    still = reward_with_state(env, qpos=below, qvel={"ball_x": 0.0, "ball_z": 0.0})
    d = np.linalg.norm(physics.ball_to_target())
    dist_term = 1 - 0.5 * (0.5 - d) / 0.25
    assert physics.in_target() == 0.0 and close(still, dist_term / 3), (still, d)
    fast = reward_with_state(env, qpos=below, qvel={"ball_x": 6.0, "ball_z": 0.0})
    diag = reward_with_state(env, qpos=below, qvel={"ball_x": -3.0 * 0.6, "ball_z": 3.0 * 0.8})  # |v| = 3
    assert close(fast, (dist_term + 2) / 3), fast
    assert close(diag, (dist_term + 2 * 0.5) / 3), diag
    assert fast > diag > still > inside
    # starts: mostly inside the cup (only 10% may start anywhere collision-free)
    env = load("cup-spin", 11)
    starts_inside = []
    for _ in range(40):
        env.reset()
        assert env.physics.data.ncon == 0
        starts_inside.append(env.physics.in_target())
    assert sum(starts_inside) >= 30, sum(starts_inside)
    catch = suite.load("ball_in_cup", "catch", task_kwargs={"random": 11})
    catch_inside = []
    for _ in range(40):
        catch.reset()
        catch_inside.append(catch.physics.in_target())
    assert sum(catch_inside) < sum(starts_inside), (sum(catch_inside), sum(starts_inside))


def check_pendulum():
    env = load("pendulum-spin", 0)
    env.reset()
    for rate, want in ((10.0, 1.0), (-10.0, 1.0), (9.0, 1.0), (4.5, 0.5), (-4.5, 0.5), (0.0, 0.0), (6.75, 0.75)):
        got = reward_with_state(env, qvel={"hinge": rate})
        assert close(got, want), (rate, got, want)
    # upright at rest scores 0 (swing-up would give 1)
    assert close(reward_with_state(env, qpos={"hinge": 0.0}, qvel={"hinge": 0.0}), 0.0)
    # a crude energy-pumping controller (torque along the velocity) earns reward
    env.reset()
    total = 0.0
    ts = None
    for _ in range(1000):
        omega = float(env.physics.named.data.qvel["hinge"][0])
        ts = env.step(np.array([1.0 if omega >= 0 else -1.0]))
        total += ts.reward
    assert ts.last()
    assert total > 100, total


def main() -> int:
    checks = [("task list / unknown name", check_task_list)]
    checks += [(f"generic {name}", (lambda n=name: check_generic(n))) for name in EXPECTED_TASKS]
    checks += [
        ("reward walker-*-backwards", check_walker),
        ("reward cheetah-run-backwards", check_cheetah_run_backwards),
        ("reward cheetah-run-front/back", check_cheetah_run_one_foot),
        ("reward cheetah-jump", check_cheetah_jump),
        ("reward hopper-hop-backwards", check_hopper),
        ("reward reacher-three-*", check_reacher),
        ("reward cup-spin", check_cup),
        ("reward pendulum-spin", check_pendulum),
    ]
    return run(checks)


if __name__ == "__main__":
    sys.exit(main())
