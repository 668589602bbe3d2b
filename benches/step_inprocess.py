"""In-process stepping of a bridge task, the reference for `successrl bench bridge`.

Builds the task with the bridge's own constructors (`successrl_sim.sources`, so action
scaling and observation flattening cost the same on both sides) and steps uniform-random
actions, resetting at episode ends. Prints JSON: {"steps_per_second": ...}.
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402

from successrl_sim.sources import make  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--source", required=True)
ap.add_argument("--name", required=True)
ap.add_argument("--episode-steps", type=int, required=True)
ap.add_argument("--action-repeat", type=int, default=1)
ap.add_argument("--steps", type=int, required=True)
args = ap.parse_args()

env = make(args.source, args.name, args.episode_steps, args.action_repeat)
rng = np.random.default_rng(0)
actions = rng.uniform(-1, 1, (args.steps, env.action_dim)).astype(np.float32)
env.reset(0)
for a in actions[:100]:  # warm-up
    env.step(a)
env.reset(1)
episode = 2
start = time.perf_counter()
for a in actions:
    _, _, terminated, truncated, _ = env.step(a)
    if terminated or truncated:
        env.reset(episode)
        episode += 1
elapsed = time.perf_counter() - start
print(json.dumps({"steps_per_second": args.steps / elapsed}))
