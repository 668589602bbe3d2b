"""Checks for successrl_sim.datasets (the dataset readers and their frame stream) and
successrl_sim.collect (the server's --collect-minari / --collect-exorl hooks).

Data is made here: real Minari datasets recorded through the server (Pendulum-v1) and
through the hook (PointMaze, Dict observations), ExORL files recorded through the server
(walker/run), and the TD-MPC2 fixture deep/tests/data/tdmpc2/chunk_0.pt (values by the
formula in its make_chunk.py; read without torch). Every read-back transition is compared
with what was served. Broken files must make the reader exit with status 2 and a message
naming the file, the episode and the key.

Run: python deep/python/tests/test_datasets.py   (no pytest needed; exit code 1 on failure)
"""

import argparse
import collections
import io
import json
import os
import pickle
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile
from typing import NamedTuple

os.environ.setdefault("MUJOCO_GL", "disable")
PACKAGE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, PACKAGE_DIR)

import h5py  # noqa: E402
import numpy as np  # noqa: E402

from checks import run  # noqa: E402
from successrl_sim import collect  # noqa: E402
from successrl_sim import protocol as p  # noqa: E402
from successrl_sim.datasets import DataError, open_dataset  # noqa: E402
from successrl_sim.sources import DICT_ORDER, Gymnasium  # noqa: E402

FIXTURE = os.path.join(PACKAGE_DIR, "..", "tests", "data", "tdmpc2", "chunk_0.pt")
# (task index, native obs width, native action width) per row; see make_chunk.py.
FIXTURE_ROWS = [(0, 24, 6), (7, 3, 1), (30, 39, 4), (65, 39, 4), (20, 24, 6), (12, 8, 2)]
TMP = tempfile.mkdtemp(prefix="successrl_datasets_")
ENV = {**os.environ, "PYTHONPATH": PACKAGE_DIR, "MUJOCO_GL": "disable"}


# ----------------------------------------------------------------------------- helpers


def serve(server_args, script):
    """Drives `python -m successrl_sim` through SCRIPT (("reset", seed) / ("step", action)
    items, then QUIT); returns the served episodes as dicts of lists."""
    child = subprocess.Popen([sys.executable, "-m", "successrl_sim", *server_args], env=ENV,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    magic, obs_dim, action_dim = p.HELLO.unpack(child.stdout.read(p.HELLO.size))
    assert magic == p.MAGIC, (magic, child.stderr.read().decode())
    episodes = []

    def read_obs():
        return np.frombuffer(child.stdout.read(4 * obs_dim), "<f4")

    for op, arg in script:
        if op == "reset":
            child.stdin.write(p.RESET + p.SEED.pack(arg))
            child.stdin.flush()
            assert child.stdout.read(1) == bytes([p.OK])
            episodes.append({"obs": [read_obs()], "actions": [], "rewards": [], "flags": []})
        else:
            action = np.asarray(arg, "<f4")
            assert action.size == action_dim
            child.stdin.write(p.STEP + action.tobytes())
            child.stdin.flush()
            status, reward, flags = p.STEP_HEAD.unpack(child.stdout.read(p.STEP_HEAD.size))
            assert status == p.OK, child.stderr.read().decode()
            ep = episodes[-1]
            ep["actions"].append(action)
            ep["rewards"].append(reward)
            ep["flags"].append(flags)
            ep["obs"].append(read_obs())
    child.stdin.write(p.QUIT)
    child.stdin.close()
    rc = child.wait(60)
    assert rc == 0, (rc, child.stdout.read(), child.stderr.read().decode()[-3000:])
    return episodes


def script(rng, seeds, steps, action_dim):
    out = []
    for seed, n in zip(seeds, steps):
        out.append(("reset", seed))
        out += [("step", rng.uniform(-1, 1, action_dim)) for _ in range(n)]
    return out


def reader(*args):
    """Runs `python -m successrl_sim.datasets ARGS`: (status, stdout bytes, stderr text)."""
    r = subprocess.run([sys.executable, "-m", "successrl_sim.datasets", *args], env=ENV,
                       capture_output=True, timeout=120)
    return r.returncode, r.stdout, r.stderr.decode()


def parse_frames(data):
    """Decodes the frame stream as the module docstring specifies (independently of the
    writer): (META header, [(EPIS header, arrays)], DONE header)."""
    pos, frames = 0, []
    while pos < len(data):
        tag, length = struct.unpack_from("<4sI", data, pos)
        header = json.loads(data[pos + 8: pos + 8 + length])
        pos += 8 + length
        arrays = None
        if tag == b"EPIS":
            t, meta = header["steps"], frames[0][1]
            arrays = {}
            for key, dtype, count in (("obs", "<f4", (t + 1) * meta["obs_dim"]),
                                      ("actions", "<f4", t * meta["action_dim"]),
                                      ("rewards", "<f8", t), ("terminated", "u1", t),
                                      ("truncated", "u1", t)):
                arrays[key] = np.frombuffer(data, dtype, count, pos)
                pos += arrays[key].nbytes
        frames.append((tag, header, arrays))
    tags = [f[0] for f in frames]
    assert tags[0] == b"META" and tags[-1] == b"DONE" and set(tags[1:-1]) <= {b"EPIS"}, tags
    return frames[0][1], [(h, a) for _, h, a in frames[1:-1]], frames[-1][1]


def check_stream_matches(args, meta, episodes):
    """The subprocess's frames carry exactly what the in-process reader yields."""
    rc, out, err = reader(*args)
    assert rc == 0, err
    got_meta, got, done = parse_frames(out)
    assert got_meta == meta, (got_meta, meta)
    assert len(got) == len(episodes) == meta["episodes"] == done["episodes"]
    assert done["steps"] == sum(len(e.rewards) for e in episodes)
    for (header, arrays), ep in zip(got, episodes):
        assert header == {"file": ep.file, "episode": ep.episode, "task": ep.task, "steps": len(ep.rewards)}
        for key in arrays:
            np.testing.assert_array_equal(arrays[key], getattr(ep, key).ravel())


def expect_failure(args, *parts):
    rc, out, err = reader(*args)
    assert rc == 2, (rc, err)
    assert "Traceback" not in err and err.count("\n") == 1, err
    for part in parts:
        assert part in err, (part, err)
    print("     ", err.strip()[:300])
    return err


def flag_arrays(ep):
    flags = np.asarray(ep["flags"])
    return (flags & p.TERMINATED != 0).astype(np.uint8), (flags & p.TRUNCATED != 0).astype(np.uint8)


# ----------------------------------------------------------------------------- minari

PENDULUM_DIR = os.path.join(TMP, "minari")
PENDULUM_ID = "test/pendulum/random-v0"


def pendulum_dataset():
    """Records 3 Pendulum episodes through the server: two end at the 5-step limit, the
    third is cut by QUIT after 3 steps. One action is outside [-1, 1] (the server clips)."""
    steps = script(np.random.default_rng(0), [11, 12, 13], [5, 5, 3], 1)
    steps[2] = ("step", np.array([1.5]))
    steps[3] = ("step", np.array([-1.0]))
    served = serve(["--source", "gymnasium", "--name", "Pendulum-v1", "--episode-steps", "5",
                    "--collect-minari", PENDULUM_ID, "--collect-dir", PENDULUM_DIR,
                    "--ref-min-score", "-1000", "--ref-max-score", "-100", "--algorithm", "random"],
                   steps)
    return served, os.path.join(PENDULUM_DIR, PENDULUM_ID)


PENDULUM = None


def check_minari_pendulum_via_server():
    global PENDULUM
    served, path = PENDULUM = pendulum_dataset()
    meta, episodes = open_dataset("minari", path)
    episodes = list(episodes)
    assert meta == {"format": "minari", "source": path, "obs_dim": 3, "action_dim": 1, "episodes": 3,
                    "dataset_id": PENDULUM_ID, "ref_min_score": -1000.0, "ref_max_score": -100.0,
                    "tasks": 1}, meta
    for i, (ep, want) in enumerate(zip(episodes, served)):
        assert ep.episode == f"episode_{i}" and ep.file.endswith("data/main_data.hdf5") and ep.task == 0
        np.testing.assert_array_equal(ep.obs, np.stack(want["obs"]))
        np.testing.assert_array_equal(ep.actions, np.clip(np.stack(want["actions"]), -1, 1))
        np.testing.assert_array_equal(ep.rewards, np.asarray(want["rewards"]))
        terminated, truncated = flag_arrays(want)
        np.testing.assert_array_equal(ep.terminated, terminated)
        if i < 2:  # ended by the time limit as served
            np.testing.assert_array_equal(ep.truncated, truncated)
        assert ep.truncated.tolist() == [0] * (len(ep.rewards) - 1) + [1], ep.truncated
    assert [len(e.rewards) for e in episodes] == [5, 5, 3]
    assert episodes[0].actions[1, 0] == 1.0 and episodes[0].actions[2, 0] == -1.0
    check_stream_matches(["--format", "minari", "--source", path], meta, episodes)
    # The data/ directory itself is accepted too.
    meta_data, _ = open_dataset("minari", os.path.join(path, "data"))
    assert meta_data["episodes"] == 3


def check_minari_pointmaze_dict_order():
    os.environ["MINARI_DATASETS_PATH"] = os.path.join(TMP, "pointmaze")
    env = Gymnasium("PointMaze_MediumDense-v3", 20, 1)
    hook = collect.MinariHook(env, "test/pointmaze/random-v0", os.path.join(TMP, "pointmaze"), None, None, None)
    rng = np.random.default_rng(1)
    served = []
    for seed in (3, 4):
        obs = env.reset(seed)
        hook.reset(obs)
        ep = {"obs": [obs], "actions": [], "rewards": [], "terminated": [], "truncated": []}
        for _ in range(20):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            obs, r, te, tr, _ = env.step(a)
            hook.step(a, obs, r, te, tr)
            for key, v in zip(("obs", "actions", "rewards", "terminated", "truncated"), (obs, a, r, te, tr)):
                ep[key].append(v)
        served.append(ep)
    hook.quit()
    path = os.path.join(TMP, "pointmaze", "test/pointmaze/random-v0")
    meta, episodes = open_dataset("minari", path)
    episodes = list(episodes)
    assert meta["obs_dim"] == 8 and meta["action_dim"] == 2 and meta["episodes"] == 2, meta
    assert meta["ref_min_score"] is None and meta["dataset_id"] == "test/pointmaze/random-v0"
    with h5py.File(os.path.join(path, "data", "main_data.hdf5")) as f:
        for i, (ep, want) in enumerate(zip(episodes, served)):
            group = f[f"episode_{i}/observations"]
            assert list(group) != list(DICT_ORDER)  # HDF5 lists keys alphabetically
            flat = np.concatenate([group[k][()] for k in DICT_ORDER], axis=1).astype(np.float32)
            np.testing.assert_array_equal(ep.obs, flat)
            np.testing.assert_array_equal(ep.obs, np.stack(want["obs"]))
            # Bounds are [-1, 1]: the stored actions pass through unchanged.
            np.testing.assert_array_equal(ep.actions, f[f"episode_{i}/actions"][()].astype(np.float32))
            np.testing.assert_array_equal(ep.actions, np.stack(want["actions"]))
            np.testing.assert_array_equal(ep.rewards, np.asarray(want["rewards"]))
            np.testing.assert_array_equal(ep.terminated, np.asarray(want["terminated"], np.uint8))
            np.testing.assert_array_equal(ep.truncated, np.asarray(want["truncated"], np.uint8))
            assert ep.truncated[-1] == 1 and ep.truncated[:-1].sum() == 0


def check_collect_refusals():
    base = dict(collect_minari=None, collect_dir=TMP, ref_min_score=None, ref_max_score=None,
                collect_exorl=None, algorithm=None, name="walker/run")
    cases = [
        (dict(source="dmc", action_repeat=2, collect_exorl=TMP), "action-repeat 1"),
        (dict(source="dmc", action_repeat=1, collect_minari="test/x/random-v0"), "--source gymnasium"),
        (dict(source="gymnasium", action_repeat=1, collect_exorl=TMP), "--source dmc"),
        (dict(source="gymnasium", action_repeat=1, collect_minari="test/x/random-v0", ref_max_score=1.0), "both"),
    ]
    env = Gymnasium("Pendulum-v1", 5, 1)
    for overrides, words in cases:
        try:
            collect.make_hook(argparse.Namespace(**{**base, **overrides}), env)
        except ValueError as e:
            assert words in str(e), (words, e)
        else:
            raise AssertionError(f"no refusal for {overrides}")
    # The server reports a refusal through its error frame (status 3).
    r = subprocess.run([sys.executable, "-m", "successrl_sim", "--source", "gymnasium", "--name", "Pendulum-v1",
                        "--episode-steps", "5", "--collect-minari", PENDULUM_ID, "--collect-dir", PENDULUM_DIR],
                       env=ENV, capture_output=True, timeout=60)
    status, length = p.ERROR_HEAD.unpack_from(r.stdout)
    assert r.returncode == 3 and status == p.ERROR, (r.returncode, r.stdout[:200])
    assert b"already exists" in r.stdout[p.ERROR_HEAD.size:], r.stdout


# ----------------------------------------------------------------------------- exorl

EXORL_DIR = os.path.join(TMP, "exorl")
EXORL = None


def check_exorl_walker_via_server():
    global EXORL
    served = serve(["--source", "dmc", "--name", "walker/run", "--episode-steps", "30",
                    "--collect-exorl", EXORL_DIR, "--algorithm", "random"],
                   script(np.random.default_rng(2), [21, 22], [30, 30], 6))
    buffer = os.path.join(EXORL_DIR, "walker", "random", "buffer")
    names = sorted(os.listdir(buffer))
    assert len(names) == 2 and all(n.endswith(("_0_30.npz", "_1_30.npz")) for n in names), names
    EXORL = served, os.path.join(EXORL_DIR, "walker", "random")
    args = ["--relabel-source", "dmc", "--relabel-name", "walker/run"]
    meta, episodes = open_dataset("exorl", EXORL[1], "dmc", "walker/run")
    episodes = list(episodes)
    assert meta["obs_dim"] == 24 and meta["action_dim"] == 6 and meta["episodes"] == 2, meta
    for i, (ep, want) in enumerate(zip(episodes, served)):
        assert ep.episode == f"episode_{i}", ep.episode
        np.testing.assert_array_equal(ep.obs, np.stack(want["obs"]))
        np.testing.assert_array_equal(ep.actions, np.stack(want["actions"]))
        # Relabelling recomputes the reward from the stored state after mj_forward; the
        # simulator computed it from the same state after mj_step1: the position and
        # velocity quantities a reward reads are the same, bit for bit.
        np.testing.assert_array_equal(ep.rewards, np.asarray(want["rewards"]))
        terminated, truncated = flag_arrays(want)
        np.testing.assert_array_equal(ep.terminated, terminated)
        np.testing.assert_array_equal(ep.truncated, truncated)
        # Time convention: row idx of the file holds transition idx (row 0 is the reset).
        with np.load(ep.file) as z:
            np.testing.assert_array_equal(z["reward"][1:, 0], np.float32(want["rewards"]))
            assert z["reward"][0, 0] == 0 and (z["action"][0] == 0).all() and z["discount"][0, 0] == 1
            np.testing.assert_array_equal(z["observation"][0], want["obs"][0])
    check_stream_matches(["--format", "exorl", "--source", EXORL[1], *args], meta, episodes)
    # Another task's relabelling gives other rewards; a custom TD-MPC2 task works too.
    _, walk = open_dataset("exorl", EXORL[1], "dmc", "walker/walk")
    assert not np.array_equal(next(walk).rewards, episodes[0].rewards)
    _, backwards = open_dataset("exorl", os.path.join(EXORL[1], "buffer"), "dmc", "walker-run-backwards")
    assert len(list(backwards)) == 2
    try:
        list(open_dataset("exorl", EXORL[1], "dmc", "cheetah/run")[1])
    except DataError as e:
        assert "_0_30.npz: episode_0: key 'observation' has 24 values per row" in str(e), e
    else:
        raise AssertionError("cheetah/run accepted walker observations")
    expect_failure(["--format", "exorl", "--source", EXORL[1]], "--relabel-name")


# ----------------------------------------------------------------------------- tdmpc2


def check_tdmpc2_fixture():
    meta, episodes = open_dataset("tdmpc2", FIXTURE)
    episodes = list(episodes)
    assert meta == {"format": "tdmpc2", "source": FIXTURE, "obs_dim": 39, "action_dim": 6, "episodes": 6,
                    "dataset_id": None, "ref_min_score": None, "ref_max_score": None, "tasks": 80}, meta
    t = np.arange(101, dtype=np.float64)
    for n, (ep, (task, obs_w, act_w)) in enumerate(zip(episodes, FIXTURE_ROWS)):
        assert ep.episode == f"row {n}" and ep.task == task and len(ep.rewards) == 100
        obs = np.zeros((101, 39))
        obs[:, :obs_w] = n * 1000 + t[:, None] + np.arange(obs_w)[None, :] / 64
        np.testing.assert_array_equal(ep.obs, obs.astype(np.float32))
        # Transition i takes action[i+1] and reward[i+1]: the NaN filler at 0 is dropped.
        act = np.zeros((100, 6))
        steps = np.arange(1, 101)
        act[:, :act_w] = ((n + steps[:, None] + np.arange(act_w)[None, :]) % 17) / 8 - 1
        np.testing.assert_array_equal(ep.actions, act.astype(np.float32))
        np.testing.assert_array_equal(ep.rewards, n + steps / 128)
        assert not ep.terminated.any() and ep.truncated.tolist() == [0] * 99 + [1]
    directory = os.path.dirname(FIXTURE)
    meta_dir, _ = open_dataset("tdmpc2", directory)
    assert meta_dir["episodes"] == 6
    check_stream_matches(["--format", "tdmpc2", "--source", FIXTURE], meta, episodes)
    assert "torch" not in sys.modules


class Global:
    """A pickle global by name (torch and tensordict are not importable here)."""

    def __init__(self, module, name):
        self.module, self.name = module, name

    def __call__(self, *args):  # pickle's save_reduce only accepts callables
        raise NotImplementedError


class Storage(NamedTuple):
    kind: str  # torch storage class name
    key: str
    array: np.ndarray  # flat


class Tensor(NamedTuple):
    storage: Storage
    offset: int
    size: tuple
    stride: tuple  # in elements


class OldTensorDict(NamedTuple):
    state: dict  # its __dict__: _tensordict, _batch_size, _device


class TorchLikePickler(pickle._Pickler):
    """Writes a data.pkl the way torch.save does (tensors as _rebuild_tensor_v2 over
    persistent storages) and an older tensordict's state-dict pickle (the class, then
    BUILD with its __dict__), without torch."""

    dispatch = dict(pickle._Pickler.dispatch)
    dispatch[Global] = lambda self, g: self.write(pickle.GLOBAL + f"{g.module}\n{g.name}\n".encode())

    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", Global("torch", obj.kind), obj.key, "cpu", obj.array.size)
        return None

    def reducer_override(self, obj):
        if isinstance(obj, Tensor):
            args = (obj.storage, obj.offset, obj.size, obj.stride, False, collections.OrderedDict())
            return Global("torch._utils", "_rebuild_tensor_v2"), args
        if isinstance(obj, OldTensorDict):
            return Global("tensordict.tensordict", "TensorDict"), (), obj.state
        return NotImplemented


def check_tdmpc2_old_pickle_and_strides():
    """An older state-dict TensorDict pickle, a strided (transposed) tensor, a storage
    offset, and int64 / float64 storages."""
    rows, width = 2, 3
    n, t, j = np.meshgrid(np.arange(rows), np.arange(101), np.arange(width), indexing="ij")
    obs = (n * 1000 + t + j / 64).astype(np.float32)
    action = ((n[..., :2] + t[..., :2]) % 17 / 8 - 1).astype(np.float32)
    action[:, 0] = np.nan
    reward = (n[..., 0] + t[..., 0] / 128).astype(np.float64)
    reward[:, 0] = np.nan
    task = np.array([[3] * 101, [40] * 101], np.int64)
    storages = [
        Storage("FloatStorage", "0", np.ascontiguousarray(obs.transpose(2, 1, 0)).ravel()),
        Storage("FloatStorage", "1", np.concatenate([np.zeros(5, np.float32), action.ravel()])),
        Storage("DoubleStorage", "2", reward.ravel()),
        Storage("LongStorage", "3", task.ravel()),
    ]
    td = OldTensorDict({"_tensordict": {
        "obs": Tensor(storages[0], 0, obs.shape, (1, rows, 101 * rows)),
        "action": Tensor(storages[1], 5, action.shape, (202, 2, 1)),
        "reward": Tensor(storages[2], 0, reward.shape, (101, 1)),
        "task": Tensor(storages[3], 0, task.shape, (101, 1)),
    }, "_batch_size": (rows, 101), "_device": None})
    stream = io.BytesIO()
    TorchLikePickler(stream, protocol=2).dump(td)
    path = os.path.join(TMP, "old_tensordict.pt")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        z.writestr("archive/data.pkl", stream.getvalue())
        z.writestr("archive/byteorder", "little")
        for s in storages:
            z.writestr(f"archive/data/{s.key}", s.array.tobytes())
    meta, episodes = open_dataset("tdmpc2", path)
    assert (meta["obs_dim"], meta["action_dim"], meta["episodes"]) == (3, 2, 2), meta
    for i, ep in enumerate(episodes):
        assert ep.task == task[i, 0]
        np.testing.assert_array_equal(ep.obs, obs[i])
        np.testing.assert_array_equal(ep.actions, action[i, 1:])
        np.testing.assert_array_equal(ep.rewards, reward[i, 1:])


# ----------------------------------------------------------------------------- bad data


def copy_dataset(src, name):
    dst = os.path.join(TMP, "bad", name)
    shutil.copytree(src, dst)
    return dst


def check_bad_minari():
    src = PENDULUM[1]
    cut = copy_dataset(src, "cut")
    h5 = os.path.join(cut, "data", "main_data.hdf5")
    with open(h5, "r+b") as f:
        f.truncate(os.path.getsize(h5) // 2)
    expect_failure(["--format", "minari", "--source", cut], h5)

    no_rewards = copy_dataset(src, "no_rewards")
    h5 = os.path.join(no_rewards, "data", "main_data.hdf5")
    with h5py.File(h5, "a") as f:
        del f["episode_1/rewards"]
    expect_failure(["--format", "minari", "--source", no_rewards], f"{h5}: episode_1: missing key 'rewards'")

    short_obs = copy_dataset(src, "short_obs")
    h5 = os.path.join(short_obs, "data", "main_data.hdf5")
    with h5py.File(h5, "a") as f:
        obs = f["episode_2/observations"][()]
        del f["episode_2/observations"]
        f["episode_2/observations"] = obs[:-1]
    expect_failure(["--format", "minari", "--source", short_obs],
                   f"{h5}: episode_2: key 'observations' has 3 rows, expected 4")

    no_meta = copy_dataset(src, "no_meta")
    os.remove(os.path.join(no_meta, "data", "metadata.json"))
    expect_failure(["--format", "minari", "--source", no_meta], "metadata.json")


def check_bad_exorl():
    args = ["--relabel-source", "dmc", "--relabel-name", "walker/run"]
    corrupt = copy_dataset(EXORL[1], "corrupt")
    path = os.path.join(corrupt, "buffer", sorted(os.listdir(os.path.join(corrupt, "buffer")))[1])
    data = bytearray(open(path, "rb").read())
    data[len(data) // 3: len(data) // 3 + 64] = b"\xff" * 64
    open(path, "wb").write(bytes(data))
    expect_failure(["--format", "exorl", "--source", corrupt, *args], f"{path}: episode_1: corrupt npz")

    no_physics = copy_dataset(EXORL[1], "no_physics")
    path = os.path.join(no_physics, "buffer", sorted(os.listdir(os.path.join(no_physics, "buffer")))[0])
    with np.load(path) as z:
        kept = {k: z[k] for k in z.files if k != "physics"}
    np.savez_compressed(path, **kept)
    expect_failure(["--format", "exorl", "--source", no_physics, *args], f"{path}: episode_0: missing key 'physics'")
    assert path.endswith("_0_30.npz")


def rewrite_zip(src, dst, change):
    """Copies a torch.save archive (entries stored), passing each entry through CHANGE."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, change(info.filename, zin.read(info)))


def check_bad_tdmpc2():
    class Evil:
        def __reduce__(self):
            return os.system, ("echo should-not-run",)

    evil = os.path.join(TMP, "bad", "evil.pt")
    rewrite_zip(FIXTURE, evil, lambda name, b: pickle.dumps(Evil(), protocol=2) if name.endswith("data.pkl") else b)
    err = expect_failure(["--format", "tdmpc2", "--source", evil], evil, "unsupported pickle global", "system")
    assert "should-not-run" not in err

    def task_changes(name, data):
        values = np.frombuffer(data, "<i4") if len(data) == 6 * 101 * 4 else None
        if values is None or not np.isin(values, [t for t, _, _ in FIXTURE_ROWS]).all():
            return data  # not the task storage (the reward storage has the same size)
        values = values.copy()
        values[2 * 101 + 50] = 31
        return values.tobytes()

    mixed = os.path.join(TMP, "bad", "mixed_task.pt")
    rewrite_zip(FIXTURE, mixed, task_changes)
    expect_failure(["--format", "tdmpc2", "--source", mixed], f"{mixed}: row 2: key 'task' changes along the row")


def main():
    checks = [
        check_minari_pendulum_via_server,
        check_minari_pointmaze_dict_order,
        check_collect_refusals,
        check_exorl_walker_via_server,
        check_tdmpc2_fixture,
        check_tdmpc2_old_pickle_and_strides,
        check_bad_minari,
        check_bad_exorl,
        check_bad_tdmpc2,
    ]
    os.makedirs(os.path.join(TMP, "bad"))
    try:
        return run(checks)
    finally:
        shutil.rmtree(TMP, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
