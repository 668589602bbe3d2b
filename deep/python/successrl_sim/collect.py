"""Records what the simulator server serves, as a Minari or an ExORL dataset, so data
collected by the Rust runner can be read back by `datasets.py`.

    python -m successrl_sim --source gymnasium --name Pendulum-v1 --episode-steps 200 \
        --collect-minari successrl/pendulum/random-v0 --collect-dir DIR \
        [--ref-min-score X --ref-max-score Y] [--algorithm NAME]
    python -m successrl_sim --source dmc --name walker/run --episode-steps 1000 \
        --collect-exorl DIR [--algorithm NAME]

Minari: `minari.DataCollector` wraps the gymnasium env and records it; on QUIT the
dataset is written to DIR/<dataset_id>/data. ExORL: every served episode becomes
DIR/<domain>/<algorithm>/buffer/<stamp>_<idx>_<len>.npz with the keys of
ExORL's replay buffers (denisyarats/exorl, `np.savez_compressed`); <stamp> is the local time plus the process id
(parallel children never share a name), <idx> counts this process's episodes.

An episode cut short (a reset or QUIT before it ended) is recorded too, its last step
marked truncated, as Minari does. Both need --action-repeat 1: the recorded simulator
steps are then exactly the served steps.
"""

import datetime
import os
import warnings

import numpy as np


def add_args(ap):
    ap.add_argument("--collect-minari", metavar="DATASET_ID", help="gymnasium: record a Minari dataset")
    ap.add_argument("--collect-dir", help="MINARI_DATASETS_PATH for --collect-minari")
    ap.add_argument("--ref-min-score", type=float)
    ap.add_argument("--ref-max-score", type=float)
    ap.add_argument("--collect-exorl", metavar="DIR", help="dmc: record ExORL episode files under DIR")
    ap.add_argument("--algorithm", help="algorithm name stored with the data")


class Hook:
    """What the server calls at each served reset / step and at QUIT; records nothing."""

    def reset(self, obs):
        pass

    def step(self, action, obs, reward, terminated, truncated):
        pass

    def quit(self):
        pass


def make_hook(args, env):
    if args.collect_minari is None and args.collect_exorl is None:
        return Hook()
    if args.collect_minari is not None and args.collect_exorl is not None:
        raise ValueError("--collect-minari and --collect-exorl are exclusive")
    if args.action_repeat != 1:
        raise ValueError(
            f"collection records simulator steps: needs --action-repeat 1, got {args.action_repeat}")
    if args.collect_minari is not None:
        if args.source != "gymnasium":
            raise ValueError(f"--collect-minari needs --source gymnasium, got {args.source}")
        if args.collect_dir is None:
            raise ValueError("--collect-minari needs --collect-dir")
        return MinariHook(env, args.collect_minari, args.collect_dir, args.ref_min_score,
                          args.ref_max_score, args.algorithm)
    if args.source != "dmc":
        raise ValueError(f"--collect-exorl needs --source dmc, got {args.source}")
    return ExorlHook(env, args.name, args.collect_exorl, args.algorithm or "successrl")


class MinariHook(Hook):
    """Wraps `env.env` (a sources.Gymnasium's gymnasium env) in minari.DataCollector."""

    def __init__(self, env, dataset_id, folder, ref_min, ref_max, algorithm):
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(folder)
        import minari
        from minari.dataset.minari_dataset import parse_dataset_id
        from minari.storage import get_dataset_path

        parse_dataset_id(dataset_id)  # a malformed id fails now, not after collecting
        self.path = get_dataset_path(dataset_id)
        if self.path.exists():
            raise ValueError(f"Minari dataset {self.path} already exists")
        if (ref_min is None) != (ref_max is None):
            # Given one, minari estimates the other from 100 random-policy episodes.
            raise ValueError("give both --ref-min-score and --ref-max-score, or neither")
        # sources.Gymnasium steps the env with float64 actions (clipped into the bounds),
        # which a float32 Box's contains() rejects on dtype alone: one warning per step.
        warnings.filterwarnings("ignore", message="Action is not in action space", category=UserWarning)
        env.env = minari.DataCollector(env.env, record_infos=False)
        self.collector = env.env
        self.options = dict(dataset_id=dataset_id, algorithm_name=algorithm, author="successrl",
                            ref_min_score=ref_min, ref_max_score=ref_max)
        self.served, self.t = [], 0  # (steps, terminated) per served episode; open one's steps

    def _end(self, terminated):
        if self.t:
            self.served.append((self.t, bool(terminated)))
        self.t = 0

    def reset(self, obs):
        self._end(False)

    def step(self, action, obs, reward, terminated, truncated):
        self.t += 1
        if terminated or truncated:
            self._end(terminated)

    def quit(self):
        self._end(False)
        self.collector.create_dataset(**self.options)
        self._check()

    def _check(self):
        """The recorded episode boundaries must be the served ones."""
        import h5py

        with h5py.File(self.path / "data" / "main_data.hdf5", "r") as f:
            episodes = [f[f"episode_{i}"] for i in range(len(f))]
            recorded = [(int(e.attrs["total_steps"]), bool(e["terminations"][-1])) for e in episodes]
        if recorded != self.served:
            raise RuntimeError(
                f"Minari recorded episodes (steps, terminated) {recorded}, served {self.served}")


class ExorlHook(Hook):
    """Keeps the served episode (env is a sources.DmControl) and writes it as one ExORL
    file when it ends."""

    def __init__(self, env, name, folder, algorithm):
        domain = name.split("/")[0] if "/" in name else name.split("-")[0]
        self.folder = os.path.join(folder, domain, algorithm, "buffer")
        os.makedirs(self.folder, exist_ok=True)
        self.physics = env.env.physics
        self.action_dim = env.action_dim
        self.rows, self.count = None, 0

    def reset(self, obs):
        self._write()
        self.rows = {"observation": [obs], "action": [np.zeros(self.action_dim, np.float32)],
                     "reward": [0.0], "discount": [1.0], "physics": [self.physics.get_state()]}

    def step(self, action, obs, reward, terminated, truncated):
        if self.rows is None:
            raise RuntimeError("step before the first reset")
        r = self.rows
        r["observation"].append(obs)
        r["action"].append(np.clip(action, -1.0, 1.0).astype(np.float32))
        r["reward"].append(reward)
        r["discount"].append(0.0 if terminated else 1.0)
        r["physics"].append(self.physics.get_state())
        if terminated or truncated:
            self._write()

    def quit(self):
        self._write()

    def _write(self):
        """One episode file, written under a temporary name and renamed, so a killed
        child never leaves a partial file named like a complete one."""
        rows, self.rows = self.rows, None
        if rows is None or len(rows["reward"]) == 1:
            return
        steps = len(rows["reward"]) - 1
        arrays = {
            "observation": np.asarray(rows["observation"], np.float32),
            "action": np.asarray(rows["action"], np.float32),
            "reward": np.asarray(rows["reward"], np.float32)[:, None],
            "discount": np.asarray(rows["discount"], np.float32)[:, None],
            "physics": np.asarray(rows["physics"], np.float64),
        }
        stamp = f"{datetime.datetime.now():%Y%m%dT%H%M%S}-{os.getpid()}"
        name = f"{stamp}_{self.count}_{steps}.npz"
        tmp = os.path.join(self.folder, f".{name}.part")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, os.path.join(self.folder, name))
        self.count += 1
