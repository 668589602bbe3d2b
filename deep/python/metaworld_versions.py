"""What Meta-World v3 changes for data recorded in v2: rewards, success flags, dynamics.

TD-MPC2's MT80 data and its published scores come from Meta-World v2 `-goal-observable`
tasks (TD-MPC2's tdmpc2/envs/metaworld.py: action repeat 2, 100 steps, a zero action
stepped after each reset). The registry holds only Meta-World 3.x, whose v3 tasks our
runner simulates. This script measures, per task, what the version change does to the
transitions such data holds. No MT80 file is reachable here, so it records its own v2
transitions, the way TD-MPC2 steps the tasks, from Meta-World's scripted v2 policies with
Gaussian action noise (expert to random), and keeps the whole physics state of every step.

    record  (under a Python with Meta-World v2)   -> one .npz per task
    replay  (under a Python with Meta-World v3)   -> per-task rows of the comparison CSV

Two comparisons per transition and per episode:
- *same state*: the v3 task is put in the v2 transition's starting state (qpos, qvel,
  mocap) and stepped with its action; its reward and success flag are compared with the
  stored v2 ones. This is the v3 reward of the dataset's transition, one step of v3
  dynamics from the stored state.
- *open loop*: the v3 task is reset to the same placement (the v2 reset's rand_vec) and
  the episode's actions are replayed; the observations' divergence, the return and the
  episode success (TD-MPC2's score: success at the last step) are compared.

The v2 side is Meta-World at commit a9230609 (the last one before the v3 rename, on the
`mujoco` bindings; TD-MPC2 pins 04be337a, on mujoco-py, whose reward code the book's
suites chapter compares with this one). `make metaworld-versions` builds it (a clone,
installed editable: that commit's wheel lacks its assets) and runs

    .venv-mw2/bin/python deep/python/metaworld_versions.py record --out DIR --episodes 4
    .venv-sim/bin/python deep/python/metaworld_versions.py replay --data DIR --csv CSV

and the control (v2 recordings replayed in v2: the replay's own error).
"""

import argparse
import csv
import os
import sys
import tomllib

import numpy as np


def _mt80_metaworld():
    """MT80's Meta-World task ids in TD-MPC2's order, their episode length and action
    repeat, from the runner's task registry (deep/src/env/tasks.toml), their one home."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src", "env", "tasks.toml")
    with open(path, "rb") as f:
        mt80 = tomllib.load(f)["suites"]["mt80"]
    tasks = tuple(t["id"] for t in mt80["tasks"] if t["source"] == "metaworld")
    defaults = mt80["defaults"]["metaworld"]
    return tasks, defaults["episode_steps"], defaults["action_repeat"]


TASKS, STEPS, REPEAT = _mt80_metaworld()
# What a recording holds, per episode.
KEYS = ("obs", "action", "reward", "success", "state", "rand_vec", "noise")
# Action noise of the recorded episodes: a near-expert, a mediocre and a random-like policy.
NOISE = (0.1, 0.5, 2.0)


def make(version, name, seed=0):
    """The task with its placement frozen: every reset uses `env._last_rand_vec`.

    Meta-World's reset calls `reset_model` twice (its own call and gymnasium's), so with
    a fresh draw at each call (TD-MPC2's `_freeze_rand_vec = False`) some tasks keep
    quantities of the first draw (window-open's initial handle position); frozen, a
    placement resets the same way in every version and every replay."""
    import metaworld

    envs = getattr(metaworld, f"ALL_V{version}_ENVIRONMENTS_GOAL_OBSERVABLE")
    env = envs[f"{name}-v{version}-goal-observable"](seed=seed)
    env._freeze_rand_vec = True
    return env


def draw_placement(env, seed):
    """A placement drawn the task's own way (some tasks redraw until objects are apart)."""
    env._freeze_rand_vec, env.seeded_rand_vec = False, True
    env.seed(seed)
    env.reset()
    env._freeze_rand_vec = True
    return np.array(env._last_rand_vec, dtype=np.float64)


def reset(env, rand_vec):
    """TD-MPC2's reset: the placement, then one zero action whose outcome is discarded."""
    env._last_rand_vec = np.array(rand_vec, dtype=np.float64)
    # Twice: some tasks read positions the previous episode left in the model before the
    # simulator updates them (door-close's first observation), so the first reset makes
    # the state a function of the placement alone.
    env.reset()
    env.reset()
    obs, _, _, _, _ = env.step(np.zeros(4))
    return obs


def policy_for(version, name):
    """Meta-World's scripted policy for a task (class names do not all follow the task's)."""
    import metaworld.policies as pol

    want = name.replace("-", "").replace("insert", "insertion", name == "peg-insert-side")
    for attr in dir(pol):
        low = attr.lower()
        if low.startswith("sawyer") and low.endswith(f"v{version}policy"):
            if low[len("sawyer") : -len(f"v{version}policy")] == want:
                return getattr(pol, attr)()
    raise KeyError(f"no scripted v{version} policy for {name}")


def _physics_fields(d):
    # The solver's warm start too: without it a step from a set state differs by ~1e-3.
    return (d.qpos, d.qvel, d.act, d.qacc_warmstart, d.mocap_pos, d.mocap_quat)


def physics(env):
    return np.concatenate([a.ravel() for a in _physics_fields(env.data)])


def set_physics(env, state):
    import mujoco

    d, m = env.data, env.model
    i = 0
    for arr in _physics_fields(d):
        n = arr.size
        arr[...] = state[i : i + n].reshape(arr.shape)
        i += n
    mujoco.mj_forward(m, d)


def step(env, action):
    """One TD-MPC2 step: the action repeated twice, rewards summed, success of the last."""
    reward, success = 0.0, False
    for _ in range(REPEAT):
        obs, r, _, _, info = env.step(action)
        reward += float(r)
        success = bool(info["success"])
    return obs, reward, success


def record(version, name, episodes_per_noise, seed):
    """Episodes of one task: obs [E, 101, 39], actions [E, 100, 4], rewards and success
    [E, 100], the physics state before every step [E, 100, S], and each reset's rand_vec."""
    env, placer = make(version, name, seed), make(version, name, seed)
    policy = policy_for(version, name)
    rng = np.random.default_rng(seed)
    out = {k: [] for k in KEYS}
    for noise in NOISE:
        for e in range(episodes_per_noise):
            # Drawn on a second instance, so the recording env only ever sees `reset`, as
            # the replay's does.
            obs = reset(env, draw_placement(placer, seed * 1000 + len(out["obs"])))
            o, a, r, s, st = [obs], [], [], [], []
            for _ in range(STEPS):
                act = policy.get_action(obs) + noise * rng.standard_normal(4)
                act = np.clip(act, -1.0, 1.0)
                st.append(physics(env))
                obs, rew, suc = step(env, act)
                o.append(obs), a.append(act), r.append(rew), s.append(suc)
            for k, v in zip(out, (o, a, r, s, st, env._last_rand_vec, noise)):
                out[k].append(np.asarray(v))
    return {k: np.stack(v) for k, v in out.items()}


def replay(version, name, data):
    """The comparison of one task's recorded episodes with the other version."""
    env = make(version, name)
    e_n = data["obs"].shape[0]
    dr, suc_same, trans_ok = [], 0, 0
    obs_div, ret_v2, ret_v3, ep_v2, ep_v3, first_obs = [], [], [], [], [], []
    for e in range(e_n):
        obs = reset(env, data["rand_vec"][e])
        first_obs.append(np.max(np.abs(obs - data["obs"][e, 0])))
        # Open loop: the recorded actions from the same placement.
        r3, last = [], False
        for t in range(STEPS):
            obs, rew, last = step(env, data["action"][e, t])
            r3.append(rew)
            obs_div.append(np.max(np.abs(obs - data["obs"][e, t + 1])))
        ret_v2.append(data["reward"][e].sum())
        ret_v3.append(sum(r3))
        ep_v2.append(bool(data["success"][e, -1]))
        ep_v3.append(last)
        # Same state: every transition from its stored starting state.
        reset(env, data["rand_vec"][e])
        for t in range(STEPS):
            set_physics(env, data["state"][e, t])
            _, rew, suc = step(env, data["action"][e, t])
            dr.append(rew - data["reward"][e, t])
            suc_same += suc == bool(data["success"][e, t])
            trans_ok += 1
    dr = np.abs(np.asarray(dr))
    rew_scale = np.abs(data["reward"]).max()
    return {
        "task": name,
        "transitions": trans_ok,
        "reward_max_abs_diff": float(dr.max()),
        "reward_mean_abs_diff": float(dr.mean()),
        "reward_max_abs": float(rew_scale),
        "rewards_equal_1e-6": float(np.mean(dr <= 1e-6)),
        "success_flags_equal": suc_same / trans_ok,
        "reset_obs_max_abs_diff": float(np.max(first_obs)),
        "open_loop_obs_max_abs_diff": float(np.max(obs_div)),
        "return_v2_mean": float(np.mean(ret_v2)),
        "return_v3_mean": float(np.mean(ret_v3)),
        "episode_success_v2": float(np.mean(ep_v2)),
        "episode_success_v3": float(np.mean(ep_v3)),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record v2 episodes (run under Meta-World v2)")
    r.add_argument("--out", required=True)
    r.add_argument("--version", type=int, default=2)
    r.add_argument("--episodes", type=int, default=2, help="episodes per noise level")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--tasks", nargs="*", default=TASKS)
    p = sub.add_parser("replay", help="compare with another version (run under it)")
    p.add_argument("--data", required=True)
    p.add_argument("--csv", required=True)
    p.add_argument("--version", type=int, default=3)
    p.add_argument("--tasks", nargs="*", default=TASKS)
    a = ap.parse_args(argv)
    if not a.tasks:
        sys.exit("metaworld_versions: --tasks names no task")
    if a.cmd == "record" and a.episodes < 1:
        sys.exit(f"metaworld_versions: --episodes {a.episodes}: at least 1 episode per noise level")
    for name in a.tasks:
        if name not in TASKS:
            sys.exit(f"metaworld_versions: {name!r} is not one of MT80's Meta-World tasks")
    if a.cmd == "record":
        os.makedirs(a.out, exist_ok=True)
        for name in a.tasks:
            np.savez_compressed(os.path.join(a.out, f"{name}.npz"), **record(a.version, name, a.episodes, a.seed))
            print(f"recorded {name}", flush=True)
        return
    rows = []
    for name in a.tasks:
        path = os.path.join(a.data, f"{name}.npz")
        if not os.path.exists(path):
            sys.exit(f"metaworld_versions: {path}: no recording of task {name}")
        try:
            with np.load(path) as f:
                data = {k: f[k] for k in KEYS}
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"metaworld_versions: {path}: not a recording of this script ({e})")
        rows.append(replay(a.version, name, data))
        print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in rows[-1].items()), flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(a.csv)), exist_ok=True)
    with open(a.csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for row in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


if __name__ == "__main__":
    main()
