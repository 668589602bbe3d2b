"""Stable-Baselines3 SAC on a gymnasium task: the peer side of `successrl bench learn`.

Writes DIR/metrics.csv in the project's units (`step,eval_return,eval_return_std,
wall_seconds`, one row every --eval-every environment steps) so that both sides' curves
are read by the same code. Evaluation is deterministic (the actor's mean action), over
--eval-episodes episodes whose reset seeds are the project's own
(`successrl_deep::train::eval_seed`), on a separate environment built exactly as the
project's bridge builds it (`gym.make(id, max_episode_steps=...)`).

A killed run resumes from DIR/checkpoint (model, optimisers, entropy coefficient and the
replay buffer, saved after every evaluation), not bit for bit: SB3 does not save its
generators. `wall_seconds` counts from the start of this process, as the project's does.
DIR/done.json marks a finished run.
"""

import argparse
import csv
import json
import os
import shutil
import sys
import time


def eval_seed(seed, index, episodes, e):
    """The project's evaluation reset seed of episode e of evaluation `index`."""
    return (((seed ^ 0x5EEDE7A1) * 7919) % 2**64) + index * episodes + e


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True, help="gymnasium id, e.g. HalfCheetah-v5")
    p.add_argument("--episode-steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--eval-every", type=int, required=True)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--learning-starts", type=int, default=5000)
    p.add_argument("--buffer-size", type=int, default=1_000_000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--net", default="256,256", help="hidden widths of actor and critics")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--out", required=True)
    a = p.parse_args()
    # A stop request (the launcher's SIGTERM/SIGUSR1) ends the run with 128 + signal, as the
    # project's runs do; the checkpoint of the last evaluation is what a resume starts from.
    import signal

    for sig in (signal.SIGTERM, signal.SIGUSR1):
        signal.signal(sig, lambda s, _f: sys.exit(128 + s))

    t0 = time.perf_counter()
    import gymnasium as gym
    import mujoco
    import numpy as np
    import stable_baselines3
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    if a.threads > 0:
        torch.set_num_threads(a.threads)
    os.makedirs(a.out, exist_ok=True)
    metrics = os.path.join(a.out, "metrics.csv")
    ckpt = os.path.join(a.out, "checkpoint")
    done = os.path.join(a.out, "done.json")
    if os.path.exists(done):
        print(f"{a.out}: finished already", file=sys.stderr)
        return

    def make():
        return gym.make(a.env, max_episode_steps=a.episode_steps)

    env, eval_env = make(), make()
    versions = {
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }
    if os.path.exists(os.path.join(ckpt, "model.zip")):
        model = SAC.load(os.path.join(ckpt, "model.zip"), env=env, device="cpu")
        model.load_replay_buffer(os.path.join(ckpt, "replay.pkl"))
        start = model.num_timesteps
        # Rows past the checkpoint came from a session that did not save them.
        with open(metrics) as f:
            rows = [r for r in csv.DictReader(f) if int(r["step"]) <= start]
        with open(metrics, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["step", "eval_return", "eval_return_std", "wall_seconds"])
            w.writeheader()
            w.writerows(rows)
        evals = len(rows)
    else:
        width = [int(x) for x in a.net.split(",")]
        model = SAC(
            "MlpPolicy",
            env,
            learning_rate=a.learning_rate,
            buffer_size=a.buffer_size,
            learning_starts=a.learning_starts,
            batch_size=a.batch_size,
            tau=a.tau,
            gamma=a.gamma,
            train_freq=1,
            gradient_steps=1,
            policy_kwargs={"net_arch": width},
            seed=a.seed,
            device="cpu",
            verbose=0,
        )
        start, evals = 0, 0
        with open(metrics, "w") as f:
            f.write("step,eval_return,eval_return_std,wall_seconds\n")
        with open(os.path.join(a.out, "sb3.json"), "w") as f:
            json.dump({"args": vars(a), "versions": versions}, f, indent=1)

    def evaluate(index):
        returns = []
        for e in range(a.eval_episodes):
            obs, _ = eval_env.reset(seed=eval_seed(a.seed, index, a.eval_episodes, e))
            total, end = 0.0, False
            while not end:
                action, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, _ = eval_env.step(action)
                total += float(r)
                end = term or trunc
            returns.append(total)
        return float(np.mean(returns)), float(np.std(returns))

    def record(step):
        nonlocal evals
        mean, std = evaluate(evals)
        evals += 1
        with open(metrics, "a") as f:
            f.write(f"{step},{mean},{std},{time.perf_counter() - t0}\n")
        # Checkpoint beside the old one, then swap (a kill mid-save keeps the old one).
        tmp = ckpt + ".tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        os.makedirs(tmp)
        model.save(os.path.join(tmp, "model.zip"))
        model.save_replay_buffer(os.path.join(tmp, "replay.pkl"))
        shutil.rmtree(ckpt, ignore_errors=True)
        os.replace(tmp, ckpt)
        print(f"step {step}: eval_return {mean:.1f} ± {std:.1f}, {time.perf_counter() - t0:.0f} s", flush=True)

    class Evaluate(BaseCallback):
        # With one gradient step per environment step, a rollout is one step; its
        # gradient step follows the rollout, so step k's evaluation runs at the start of
        # rollout k + 1, after k updates, as in the project's loop.
        def _on_rollout_start(self):
            n = self.model.num_timesteps
            if n % a.eval_every == 0 and n // a.eval_every > evals:
                record(n)

        def _on_step(self):
            return True

    model.learn(total_timesteps=a.steps - start, callback=Evaluate(), reset_num_timesteps=False)
    if model.num_timesteps // a.eval_every > evals or model.num_timesteps % a.eval_every:
        record(model.num_timesteps)
    with open(done, "w") as f:
        json.dump({"steps": model.num_timesteps, "wall_seconds": time.perf_counter() - t0, "versions": versions}, f)
    shutil.rmtree(ckpt, ignore_errors=True)


if __name__ == "__main__":
    main()
