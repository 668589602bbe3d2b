"""Environment constructors of the benchmark suites, behind one small interface.

Every source returns an object with ``obs_dim``, ``action_dim``, ``reset(seed) -> obs``,
``step(action) -> (obs, reward, terminated, truncated, success)`` where actions are in
[-1, 1] (scaled here to the simulator's bounds) and observations are flat float32 vectors,
and ``recorder(width, height)``: a `render.Recorder` of its MuJoCo model and camera, one
frame per agent step.
Time limits are truncations (bootstrap through them); only a real terminal state is
``terminated``. The registry (`deep/src/env/tasks.toml`) says which source builds a task.

Observation order:
* gymnasium Box: as the env returns it; Dict (PointMaze): ``observation``,
  ``achieved_goal``, ``desired_goal`` (the order the Minari loader uses too).
* dm_control: the task's observation dict in its own (ordered) key order, each value
  flattened (the order of ``flat_observation=True``, used by ExORL and TD-MPC2).
* Meta-World: the 39-d goal-observable state.
"""

import numpy as np

from . import render

DICT_ORDER = ("observation", "achieved_goal", "desired_goal")


def _scale(action, low, high):
    """Maps [-1, 1] onto [low, high] per dimension (dm_control's action_scale rule)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return low + (a + 1.0) * 0.5 * (high - low)


def d4rl_hammer_reward(env):
    """D4RL's dense hammer reward and goal flag from the simulator state after a step
    (``HammerEnvV0.step`` in D4RL's ``d4rl/hand_manipulation_suite/hammer_v0.py``):

        −0.1‖palm − hammer‖ − ‖tool − nail‖ − 10‖nail − goal‖ − 0.01‖qvel‖
        + 2 if hammer and tool are above z = 0.04,
        + 25 if ‖nail − goal‖ < 0.02, + 75 more if < 0.01

    gymnasium-robotics 1.4.2's AdroitHandHammer-v1 adds +0.1‖palm − hammer‖ instead
    (fixed as v2 in 1.4.3, Gymnasium-Robotics PR #220); the D4RL datasets and reference
    scores use D4RL's sign. Same sites and bodies as both packages (``S_grasp``,
    ``Object``, ``tool``, ``S_target``, ``nail_goal``)."""
    u = env.unwrapped
    d = u.data
    hammer = d.xpos[u.obj_body_id]
    palm = d.site_xpos[u.S_grasp_site_id]
    tool = d.site_xpos[u.tool_site_id]
    nail = d.site_xpos[u.target_obj_site_id]
    goal = d.site_xpos[u.goal_site_id]
    nail_goal = np.linalg.norm(nail - goal)
    reward = -0.1 * np.linalg.norm(palm - hammer)
    reward -= np.linalg.norm(tool - nail)
    reward -= 10 * nail_goal
    reward -= 1e-2 * np.linalg.norm(d.qvel.ravel())
    if hammer[2] > 0.04 and tool[2] > 0.04:
        reward += 2
    if nail_goal < 0.020:
        reward += 25
    if nail_goal < 0.010:
        reward += 75
    return float(reward), bool(nail_goal < 0.010)


# Env ids whose online reward the bridge recomputes to match the D4RL data (the
# registry's reward_source says so for the task); success is D4RL's goal_achieved.
D4RL_REWARDS = {"AdroitHandHammer-v1": d4rl_hammer_reward}


class Gymnasium:
    """A gymnasium / gymnasium-robotics env id (D4RL tasks); for the ids in
    ``D4RL_REWARDS`` the reward and success are D4RL's, recomputed after each step."""

    def __init__(self, env_id, episode_steps, action_repeat):
        import gymnasium as gym

        if env_id.startswith(("Adroit", "PointMaze")):
            import gymnasium_robotics

            gym.register_envs(gymnasium_robotics)
        # The episode length is counted in agent steps (`self.t`); gymnasium counts
        # simulator steps.
        self.env = gym.make(env_id, max_episode_steps=episode_steps * action_repeat)
        self.reward_fn = D4RL_REWARDS.get(env_id)
        self.repeat = action_repeat
        self.limit = episode_steps
        space = self.env.observation_space
        self.keys = None
        if hasattr(space, "spaces"):
            self.keys = [k for k in DICT_ORDER if k in space.spaces]
            missing = set(space.spaces) - set(self.keys)
            if missing:
                raise ValueError(f"{env_id}: unexpected observation keys {sorted(missing)}")
            self.obs_dim = sum(int(np.prod(space[k].shape)) for k in self.keys)
        else:
            self.obs_dim = int(np.prod(space.shape))
        self.low = self.env.action_space.low.astype(np.float64)
        self.high = self.env.action_space.high.astype(np.float64)
        self.action_dim = int(self.low.size)

    def recorder(self, width, height):
        # The env's own view: its fixed camera, else its free-camera settings (what
        # gymnasium's rgb_array rendering shows).
        u = self.env.unwrapped
        # PointMaze keeps its MuJoCo env in `point_env`.
        u = getattr(u, "point_env", u)
        view = getattr(u, "mujoco_renderer", None)
        if view is None:
            raise ValueError(f"{self.env.spec.id} is not a MuJoCo env: it cannot record video")
        camera = view.camera_id
        if camera < 0:
            camera = render.free_camera(u.model, view.default_cam_config)
        return render.Recorder(u.model, u.data, camera, width, height, u.dt * self.repeat)

    def _flat(self, obs):
        if self.keys is None:
            return np.asarray(obs, dtype=np.float32).ravel()
        return np.concatenate([np.asarray(obs[k], dtype=np.float32).ravel() for k in self.keys])

    def reset(self, seed):
        self.t = 0
        obs, _ = self.env.reset(seed=seed)
        return self._flat(obs)

    def step(self, action):
        a = _scale(action, self.low, self.high)
        reward, terminated, truncated, success = 0.0, False, False, False
        for _ in range(self.repeat):
            obs, r, terminated, truncated, info = self.env.step(a)
            if self.reward_fn is None:
                r, success = float(r), bool(info.get("success", False))
            else:
                r, success = self.reward_fn(self.env)
            reward += r
            if terminated or truncated:
                break
        self.t += 1
        truncated = (truncated or self.t >= self.limit) and not terminated
        return self._flat(obs), reward, bool(terminated), truncated, success


class DmControl:
    """A dm_control suite task ``domain/task``, or one of TD-MPC2's custom tasks by its
    TD-MPC2 name (``walker-run-backwards``, ...; see `dmc_custom.py`)."""

    def __init__(self, name, episode_steps, action_repeat):
        if "/" in name:
            from dm_control import suite

            domain, task = name.split("/")
            self.env = suite.load(domain, task, task_kwargs={"random": 0})
        else:
            from . import dmc_custom

            self.env = dmc_custom.load(name, seed=0)
        spec = self.env.action_spec()
        self.low = spec.minimum.astype(np.float64)
        self.high = spec.maximum.astype(np.float64)
        self.action_dim = int(self.low.size)
        self.obs_dim = sum(int(np.prod(v.shape)) for v in self.env.observation_spec().values())
        self.repeat = action_repeat
        self.limit = episode_steps

    def recorder(self, width, height):
        # Camera 0 is what dm_control's own rendering shows by default.
        physics = self.env.physics
        camera = 0 if physics.model.ncam > 0 else render.free_camera(physics.model.ptr)
        seconds = self.env.control_timestep() * self.repeat
        return render.Recorder(
            physics.model.ptr, physics.data.ptr, camera, width, height, seconds
        )

    @staticmethod
    def _flat(obs):
        return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in obs.values()])

    def reset(self, seed):
        # dm_control draws initial states from the task's RandomState: reseed it per episode.
        self.env.task._random = np.random.RandomState(seed % 2**32)
        self.t = 0
        return self._flat(self.env.reset().observation)

    def step(self, action):
        a = _scale(action, self.low, self.high)
        reward, terminated, ended = 0.0, False, False
        for _ in range(self.repeat):
            ts = self.env.step(a)
            reward += float(ts.reward)
            if ts.last():
                # dm_control ends an episode with discount 0 at a terminal state and
                # discount 1 at its time limit.
                terminated, ended = ts.discount == 0.0, True
                break
        self.t += 1
        truncated = (ended or self.t >= self.limit) and not terminated
        return self._flat(ts.observation), reward, terminated, truncated, False


class MetaWorld:
    """A Meta-World v3 goal-observable task as TD-MPC2 sets it up: a fresh random goal
    and object placement at every reset, a zero action stepped (and its outcome
    discarded) right after the reset, rewards summed over the action repeat, success
    read from the last inner step."""

    def __init__(self, name, episode_steps, action_repeat):
        import metaworld

        envs = metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE
        key = f"{name}-v3-goal-observable"
        if key not in envs:
            raise ValueError(f"unknown Meta-World task {name!r}")
        self.env = envs[key](seed=0)
        self.env._freeze_rand_vec = False
        # Draw each reset's placement from the env's own generator (reseeded per episode
        # below) rather than numpy's global one; Meta-World's reset ignores its seed.
        self.env.seeded_rand_vec = True
        self.obs_dim = int(np.prod(self.env.observation_space.shape))
        self.low = self.env.action_space.low.astype(np.float64)
        self.high = self.env.action_space.high.astype(np.float64)
        self.action_dim = int(self.low.size)
        self.repeat = action_repeat
        self.limit = episode_steps

    def recorder(self, width, height):
        # "corner2" is the view of TD-MPC2's Meta-World videos.
        import mujoco

        model = self.env.model
        named = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "corner2") >= 0
        camera = "corner2" if named else render.free_camera(model)
        seconds = self.env.dt * self.repeat
        return render.Recorder(model, self.env.data, camera, width, height, seconds)

    def reset(self, seed):
        self.t = 0
        self.env.seed(seed % 2**32)
        obs, _ = self.env.reset()
        self.env.step(np.zeros(self.action_dim))
        return np.asarray(obs, dtype=np.float32)

    def step(self, action):
        a = _scale(action, self.low, self.high)
        reward, success = 0.0, False
        for _ in range(self.repeat):
            obs, r, _, _, info = self.env.step(a)
            reward += float(r)
            success = bool(info["success"])
        self.t += 1
        return np.asarray(obs, dtype=np.float32), reward, False, self.t >= self.limit, success


SOURCES = {"gymnasium": Gymnasium, "dmc": DmControl, "metaworld": MetaWorld}


def make(source, name, episode_steps, action_repeat):
    if source not in SOURCES:
        raise ValueError(f"unknown source {source!r} (known: {', '.join(SOURCES)})")
    return SOURCES[source](name, episode_steps, action_repeat)
