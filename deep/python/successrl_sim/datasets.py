"""Streams an offline dataset's episodes to the Rust side as binary frames on stdout.

    python -m successrl_sim.datasets --format minari --source DIR
    python -m successrl_sim.datasets --format exorl --source DIR \
        --relabel-source dmc --relabel-name walker/run
    python -m successrl_sim.datasets --format tdmpc2 --source FILE.pt|DIR

Each reader streams (one episode in memory at a time). The on-disk formats are those of
the projects' own writers (Minari's `main_data.hdf5`, ExORL's buffer `.npz`, TD-MPC2's
`torch.save`d TensorDict chunks). On a problem with the data the process writes one line
naming the file, the episode and the key to stderr and exits with status 2 (any other
failure: a traceback on stderr, status 2 too). Frames already written stay valid; a
stream without its DONE frame is incomplete.

Frame format (little-endian). Every frame is a 4-byte ASCII tag, ``u32 L``, L bytes of
UTF-8 JSON header, then a payload whose layout the tag defines:

* ``META`` (first frame, no payload): ``{"format": str, "source": str, "obs_dim": int,
  "action_dim": int, "episodes": int (number of EPIS frames that follow), "dataset_id":
  str|null, "ref_min_score": float|null, "ref_max_score": float|null, "tasks": int (1 for
  minari and exorl, 80 for tdmpc2)}``.
* ``EPIS`` (one per episode): ``{"file": str, "episode": str ("episode_3"; "row 17" for
  tdmpc2), "task": int (0 for minari and exorl, the MT80 task index for tdmpc2),
  "steps": T}``; payload: observations ``f32[(T+1) * obs_dim]`` (row 0 the reset
  observation, row T the final next observation), actions ``f32[T * action_dim]`` in the
  agent's units [-1, 1], rewards ``f64[T]``, terminated ``u8[T]``, truncated ``u8[T]``.
* ``DONE`` (last frame, no payload): ``{"episodes": int, "steps": int (transitions)}``.

The Rust reader implements exactly this; keep the two in step.
"""

import argparse
import collections
import io
import json
import os
import pickle
import re
import struct
import sys
import traceback
import zipfile
import zlib
from typing import NamedTuple

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402

from .sources import DICT_ORDER, DmControl  # noqa: E402

FRAME_HEAD = struct.Struct("<4sI")
TDMPC2_TASKS = 80
TDMPC2_LEN = 101  # observations per TD-MPC2 row: 100 transitions


class DataError(Exception):
    """An expected problem with the data: reported as one line on stderr, exit status 2."""


class Episode(NamedTuple):
    file: str
    episode: str
    task: int
    obs: np.ndarray  # f32 [T+1, obs_dim]
    actions: np.ndarray  # f32 [T, action_dim], in [-1, 1]
    rewards: np.ndarray  # f64 [T]
    terminated: np.ndarray  # u8 [T]
    truncated: np.ndarray  # u8 [T]


# ----------------------------------------------------------------------------- frames


def frame(tag, header, payload=()):
    head = json.dumps(header, allow_nan=False).encode()
    return b"".join([FRAME_HEAD.pack(tag, len(head)), head, *payload])


def episode_frame(ep):
    header = {"file": ep.file, "episode": ep.episode, "task": ep.task, "steps": len(ep.rewards)}
    payload = (
        np.ascontiguousarray(ep.obs, "<f4").tobytes(),
        np.ascontiguousarray(ep.actions, "<f4").tobytes(),
        np.ascontiguousarray(ep.rewards, "<f8").tobytes(),
        np.ascontiguousarray(ep.terminated, "u1").tobytes(),
        np.ascontiguousarray(ep.truncated, "u1").tobytes(),
    )
    return frame(b"EPIS", header, payload)


def write_stream(out, meta, episodes):
    """META, one EPIS per episode, DONE; returns (episodes, steps) written."""
    out.write(frame(b"META", meta))
    count = steps = 0
    for ep in episodes:
        out.write(episode_frame(ep))
        count += 1
        steps += len(ep.rewards)
    if count != meta["episodes"]:
        raise DataError(f"{meta['source']}: META announced {meta['episodes']} episodes, read {count}")
    out.write(frame(b"DONE", {"episodes": count, "steps": steps}))
    out.flush()
    return count, steps


def _meta(fmt, source, obs_dim, action_dim, episodes, tasks=1, dataset_id=None, ref_min=None, ref_max=None):
    return {
        "format": fmt, "source": str(source), "obs_dim": int(obs_dim), "action_dim": int(action_dim),
        "episodes": int(episodes), "dataset_id": dataset_id,
        "ref_min_score": None if ref_min is None else float(ref_min),
        "ref_max_score": None if ref_max is None else float(ref_max), "tasks": tasks,
    }


def _finite(where, key, array):
    if not np.isfinite(array).all():
        raise DataError(f"{where}: key '{key}' holds non-finite values")


def _rows(where, key, array, want, why):
    if len(array) != want:
        raise DataError(f"{where}: key '{key}' has {len(array)} rows, expected {want} ({why})")


def _last_truncated(terminated):
    """No episode continues past its end: the last transition is a truncation unless it
    is terminal (the time-limit convention of sources.py)."""
    truncated = np.zeros(len(terminated), np.uint8)
    truncated[-1] = not terminated[-1]
    return truncated


# ----------------------------------------------------------------------------- minari


def _unit_actions(actions, low, high):
    """Inverse of sources._scale, so actions are in the agent's [-1, 1]. Dimensions whose
    bounds already are [-1, 1] are passed through untouched (x -> (x+1)/2*2-1 is not exact
    in floating point)."""
    unit = (low == -1.0) & (high == 1.0)
    scaled = (actions.astype(np.float64) - low) / (high - low) * 2.0 - 1.0
    return np.where(unit, actions, scaled).astype(np.float32)


def _minari_spaces(meta_path, metadata):
    """(observation keys in DICT_ORDER or None for a Box, obs_dim, action low, high)."""
    from gymnasium import spaces
    from minari.serialization import deserialize_space

    try:
        obs_space = deserialize_space(metadata["observation_space"])
        act_space = deserialize_space(metadata["action_space"])
    except KeyError as e:
        raise DataError(f"{meta_path}: missing key {e}") from None
    except (ValueError, AssertionError, NotImplementedError) as e:
        raise DataError(f"{meta_path}: unreadable space ({type(e).__name__}: {e})") from None
    if isinstance(obs_space, spaces.Dict):
        keys = [k for k in DICT_ORDER if k in obs_space.spaces]
        extra = sorted(set(obs_space.spaces) - set(keys))
        if extra:
            raise DataError(
                f"{meta_path}: observation_space has unexpected keys {extra} (known: {DICT_ORDER})")
        subspaces = [obs_space[k] for k in keys]
    else:
        keys, subspaces = None, [obs_space]
    if not all(isinstance(s, spaces.Box) for s in subspaces):
        raise DataError(f"{meta_path}: observation_space {obs_space} is not a Box or Dict of Boxes")
    if not isinstance(act_space, spaces.Box):
        raise DataError(f"{meta_path}: action_space {act_space} is not a Box")
    low = act_space.low.astype(np.float64).ravel()
    high = act_space.high.astype(np.float64).ravel()
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
        raise DataError(
            f"{meta_path}: action_space bounds [{low}, {high}] are not finite and increasing")
    return keys, sum(int(np.prod(s.shape)) for s in subspaces), low, high


def _h5_array(where, group, key, kinds):
    """Reads one dataset of an episode group, checking it exists and is numeric."""
    import h5py

    node = group.get(key)
    if node is None:
        raise DataError(f"{where}: missing key '{key}'")
    if not isinstance(node, h5py.Dataset):
        raise DataError(f"{where}: key '{key}' is a group, expected an array")
    if node.dtype.kind not in kinds or node.ndim == 0:
        raise DataError(
            f"{where}: key '{key}' has dtype {node.dtype} and shape {node.shape}, expected numeric rows")
    return node[()]


def _minari_obs(where, group, keys, obs_dim):
    """Observations as f32 [T+1, obs_dim], Dict subgroups concatenated in DICT_ORDER."""
    if keys is None:
        obs = _h5_array(where, group, "observations", "fiu")
        parts = [("observations", obs.reshape(len(obs), -1))]
    else:
        import h5py

        sub = group.get("observations")
        if not isinstance(sub, h5py.Group):
            raise DataError(f"{where}: key 'observations' is missing or not a group of {keys}")
        extra = sorted(set(sub.keys()) - set(keys))
        if extra:
            raise DataError(f"{where}: key 'observations' has unexpected subkeys {extra}")
        parts = []
        for k in keys:
            a = _h5_array(where, sub, k, "fiu")
            parts.append((f"observations/{k}", a.reshape(len(a), -1)))
    rows = len(parts[0][1])
    for key, a in parts:
        _rows(where, key, a, rows, f"{parts[0][0]} has {rows}")
    obs = np.concatenate([a.astype(np.float32) for _, a in parts], axis=1)
    if obs.shape[1] != obs_dim:
        raise DataError(f"{where}: key 'observations' has {obs.shape[1]} values per row, "
                        f"observation_space says {obs_dim}")
    return obs


def _minari_episode(path, name, group, keys, obs_dim, low, high):
    where = f"{path}: {name}"
    obs = _minari_obs(where, group, keys, obs_dim)
    actions = _h5_array(where, group, "actions", "fiu")
    actions = actions.reshape(len(actions), -1)
    steps = len(actions)
    if steps == 0:
        raise DataError(f"{where}: key 'actions' has no rows")
    if actions.shape[1] != len(low):
        raise DataError(f"{where}: key 'actions' has {actions.shape[1]} values per row, "
                        f"action_space says {len(low)}")
    _rows(where, "observations", obs, steps + 1, f"actions has {steps}, plus the reset observation")
    flags = {}
    for key in ("rewards", "terminations", "truncations"):
        a = _h5_array(where, group, key, "fiub" if key != "rewards" else "fiu")
        if a.ndim != 1:
            raise DataError(f"{where}: key '{key}' has shape {a.shape}, expected ({steps},)")
        _rows(where, key, a, steps, f"actions has {steps}")
        flags[key] = a
    _finite(where, "observations", obs)
    _finite(where, "actions", actions)
    _finite(where, "rewards", flags["rewards"])
    return Episode(
        str(path), name, 0, obs, _unit_actions(actions, low, high),
        flags["rewards"].astype(np.float64), (flags["terminations"] != 0).astype(np.uint8),
        (flags["truncations"] != 0).astype(np.uint8),
    )


def _episode_names(path, file):
    names = {}
    for key in file.keys():
        m = re.fullmatch(r"episode_(\d+)", key)
        if m is None:
            raise DataError(f"{path}: unexpected top-level key '{key}' (expected episode_N groups)")
        names[int(m.group(1))] = key
    return [names[i] for i in sorted(names)]


def _minari_stream(path, file, names, layout):
    try:
        for name in names:
            try:
                group = file[name]
                yield _minari_episode(path, name, group, *layout)
            except OSError as e:
                raise DataError(f"{path}: {name}: unreadable HDF5 data ({e})") from None
    finally:
        file.close()


def read_minari(source):
    """A Minari dataset directory (holding data/) or its data/ directory: metadata.json
    plus main_data.hdf5 with one episode_{i} group per episode (notes, "Minari")."""
    import h5py

    data = os.path.join(source, "data") if os.path.isdir(os.path.join(source, "data")) else source
    meta_path, path = os.path.join(data, "metadata.json"), os.path.join(data, "main_data.hdf5")
    if not os.path.isfile(meta_path):
        raise DataError(f"{meta_path}: missing (is {source} a Minari dataset directory?)")
    try:
        with open(meta_path) as f:
            metadata = json.load(f)
    except (OSError, ValueError) as e:
        raise DataError(f"{meta_path}: unreadable ({e})") from None
    data_format = metadata.get("data_format", "hdf5")
    if data_format != "hdf5":
        raise DataError(f"{meta_path}: data_format {data_format!r} is not supported "
                        "(only 'hdf5'; arrow would need pyarrow)")
    keys, obs_dim, low, high = _minari_spaces(meta_path, metadata)
    if not os.path.isfile(path):
        raise DataError(f"{path}: missing")
    try:
        file = h5py.File(path, "r")
        names = _episode_names(path, file)
    except OSError as e:
        raise DataError(f"{path}: unreadable HDF5 file ({e})") from None
    total = metadata.get("total_episodes")
    if total is not None and total != len(names):
        file.close()
        raise DataError(f"{path}: holds {len(names)} episodes, {meta_path} says total_episodes {total}")
    meta = _meta(
        "minari", source, obs_dim, len(low), len(names), dataset_id=metadata.get("dataset_id"),
        ref_min=metadata.get("ref_min_score"), ref_max=metadata.get("ref_max_score"),
    )
    return meta, _minari_stream(path, file, names, (keys, obs_dim, low, high))


# ----------------------------------------------------------------------------- exorl


def _exorl_files(source):
    """(idx, length, path) of `<stamp>_<idx>_<len>.npz` in SOURCE or SOURCE/buffer, by idx
    then name."""
    folder = os.path.join(source, "buffer") if os.path.isdir(os.path.join(source, "buffer")) else source
    if not os.path.isdir(folder):
        raise DataError(f"{source}: not a directory")
    files = []
    for name in os.listdir(folder):
        if not name.endswith(".npz"):
            continue
        m = re.fullmatch(r".+_(\d+)_(\d+)\.npz", name)
        if m is None:
            raise DataError(f"{os.path.join(folder, name)}: name is not <stamp>_<idx>_<len>.npz")
        files.append((int(m.group(1)), int(m.group(2)), name))
    if not files:
        raise DataError(f"{folder}: no <stamp>_<idx>_<len>.npz episode files")
    return [(idx, length, os.path.join(folder, name)) for idx, length, name in sorted(files)]


def _npz_arrays(where, path, keys):
    try:
        with np.load(path) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise DataError(f"{where}: missing key '{missing[0]}' (has {sorted(z.files)})")
            return {k: z[k] for k in keys}
    except (zipfile.BadZipFile, ValueError, EOFError, OSError, zlib.error) as e:
        raise DataError(f"{where}: corrupt npz ({type(e).__name__}: {e})") from None


def relabel(env, states):
    """ExORL's relabelling: reward of transition i (1..T) is the task's reward at the
    stored physics state i, set inside reset_context (whose exit runs mj_forward)."""
    physics, task = env.env.physics, env.env.task
    rewards = np.empty(len(states) - 1, np.float64)
    for i, state in enumerate(states[1:]):
        with physics.reset_context():
            physics.set_state(state)
        rewards[i] = task.get_reward(physics)
    return rewards


def _exorl_episode(idx, length, path, env):
    where = f"{path}: episode_{idx}"
    a = _npz_arrays(where, path, ("observation", "action", "discount", "physics"))
    steps = len(a["observation"]) - 1 if a["observation"].ndim else -1
    if steps < 1 or length != steps:
        raise DataError(f"{where}: key 'observation' has shape {a['observation'].shape}, "
                        f"the file name says {length} steps (T+1 rows)")
    widths = {"observation": env.obs_dim, "action": env.action_dim, "discount": 1,
              "physics": env.env.physics.get_state().size}
    for key, width in widths.items():
        x = a[key].reshape(len(a[key]), -1) if a[key].ndim else a[key]
        if x.ndim != 2 or x.dtype.kind not in "fiu":
            raise DataError(f"{where}: key '{key}' has shape {a[key].shape} dtype {a[key].dtype}")
        _rows(where, key, x, steps + 1, f"observation has {steps + 1}")
        if x.shape[1] != width:
            raise DataError(
                f"{where}: key '{key}' has {x.shape[1]} values per row, the relabel task needs {width}")
        a[key] = x
    terminated = (a["discount"][1:, 0] == 0).astype(np.uint8)
    if terminated[:-1].any():
        raise DataError(f"{where}: key 'discount' is 0 before the last row")
    for key in ("observation", "action", "physics"):
        _finite(where, key, a[key])
    return Episode(
        path, f"episode_{idx}", 0, a["observation"].astype(np.float32), a["action"][1:].astype(np.float32),
        relabel(env, a["physics"].astype(np.float64)), terminated, _last_truncated(terminated),
    )


def _relabel_env(relabel_source, relabel_name):
    if relabel_source is None or relabel_name is None:
        raise DataError("ExORL rewards are relabelled for a task: "
                        "pass --relabel-source dmc --relabel-name DOMAIN/TASK")
    try:
        return DmControl(relabel_name, 1, 1)  # episode length and repeat unused here
    except (ValueError, KeyError) as e:
        raise DataError(f"--relabel-name {relabel_name!r}: {e}") from None


def read_exorl(source, relabel_source=None, relabel_name=None):
    """ExORL episode files (notes, "ExORL"): transition idx in [1, T] is (obs[idx-1],
    action[idx], relabelled reward[idx], discount[idx] == 0 as terminal, obs[idx])."""
    env = _relabel_env(relabel_source, relabel_name)
    files = _exorl_files(source)
    meta = _meta("exorl", source, env.obs_dim, env.action_dim, len(files))
    return meta, (_exorl_episode(idx, length, path, env) for idx, length, path in files)


# ----------------------------------------------------------------------------- tdmpc2

_STORAGE_DTYPES = {
    "FloatStorage": "<f4", "DoubleStorage": "<f8", "HalfStorage": "<f2", "IntStorage": "<i4",
    "LongStorage": "<i8", "BoolStorage": "?", "ByteStorage": "u1",
}


class _StorageType:
    def __init__(self, dtype):
        self.dtype = np.dtype(dtype)


class _TensorDictStub:
    """Stands in for any tensordict class: keeps the `_tensordict` dict of an older,
    state-dict pickle (NEWOBJ + BUILD) or of a constructor call."""

    def __init__(self, *args, **kwargs):
        self._tensordict = kwargs.get("_tensordict", args[0] if args and isinstance(args[0], dict) else {})

    def __setstate__(self, state):
        if isinstance(state, tuple):  # (dict, slots)
            state = state[0] or state[1]
        self._tensordict = state.get("_tensordict", {})


def _make_td(cls, state):
    """tensordict._reductions._make_td(cls, state): the modern TensorDict pickle."""
    return state["_tensordict"]


def _device(*args):
    return ":".join(str(a) for a in args)


def _rebuild_tensor(storage, offset, size, stride, *_):
    """torch._utils._rebuild_tensor_v2 as a read-only numpy view of the storage."""
    size, stride = tuple(size), tuple(stride)
    last = offset + sum((n - 1) * s for n, s in zip(size, stride)) if all(size) else offset - 1
    if offset < 0 or min(stride, default=0) < 0 or last >= storage.size:
        raise pickle.UnpicklingError(
            f"tensor view {size} stride {stride} at {offset} exceeds its storage of {storage.size}")
    item = storage.itemsize
    return np.lib.stride_tricks.as_strided(
        storage[offset:], shape=size, strides=[s * item for s in stride], writeable=False
    )


class _TorchUnpickler(pickle.Unpickler):
    """Reads torch.save's data.pkl mapping tensors onto memory-mapped zip entries; only
    the globals a tensor / TensorDict pickle needs are allowed."""

    def __init__(self, stream, path, archive, prefix):
        super().__init__(stream)
        self.path, self.archive, self.prefix, self.storages = path, archive, prefix, {}

    def find_class(self, module, name):
        full = f"{module}.{name}"
        if full == "torch._utils._rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(_STORAGE_DTYPES[name])
        if full == "collections.OrderedDict":
            return collections.OrderedDict
        if full == "torch.Size":
            return tuple
        if full == "torch.device":
            return _device
        if module == "tensordict" or module.startswith("tensordict."):
            return _make_td if name == "_make_td" else _TensorDictStub
        raise DataError(f"{self.path}: unsupported pickle global {full}")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"):
            raise DataError(f"{self.path}: unsupported persistent id {pid!r}")
        _, kind, key, _location, numel = pid
        if not isinstance(kind, _StorageType):
            raise DataError(f"{self.path}: storage {key} has unsupported type {kind!r}")
        if key not in self.storages:
            self.storages[key] = self._storage(f"{self.prefix}data/{key}", kind.dtype, numel)
        return self.storages[key]

    def _storage(self, entry, dtype, numel):
        try:
            info = self.archive.getinfo(entry)
        except KeyError:
            raise DataError(f"{self.path}: missing storage entry {entry}") from None
        if info.file_size < numel * dtype.itemsize:
            raise DataError(f"{self.path}: storage entry {entry} has {info.file_size} bytes, "
                            f"expected {numel * dtype.itemsize}")
        if numel == 0:
            return np.empty(0, dtype)
        if info.compress_type != zipfile.ZIP_STORED:
            return np.frombuffer(self.archive.read(entry), dtype, count=numel)
        return np.memmap(self.path, dtype, mode="r", offset=_data_offset(self.path, info), shape=(numel,))


def _data_offset(path, info):
    """Where a stored zip entry's bytes start: after its local header (30 bytes), name and
    extra field (torch pads the local extra field to align storages)."""
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        head = f.read(30)
    if len(head) != 30 or head[:4] != b"PK\x03\x04":
        raise DataError(f"{path}: bad local zip header for {info.filename}")
    name_len, extra_len = struct.unpack("<HH", head[26:30])
    return info.header_offset + 30 + name_len + extra_len


def load_pt(path):
    """The object torch.save wrote to PATH, tensors as numpy views, without torch."""
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise DataError(f"{path}: not a torch.save zip archive (legacy .pt files are not supported: {e})") from None
    with archive:
        pickles = [n for n in archive.namelist() if n.endswith("data.pkl") and n.count("/") <= 1]
        if len(pickles) != 1:
            raise DataError(f"{path}: expected one <prefix>/data.pkl entry, found {pickles}")
        prefix = pickles[0][: -len("data.pkl")]
        if prefix + "byteorder" in archive.namelist() and archive.read(prefix + "byteorder") != b"little":
            raise DataError(f"{path}: big-endian storages are not supported")
        try:
            stream = io.BytesIO(archive.read(pickles[0]))
            return _TorchUnpickler(stream, path, archive, prefix).load()
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError,
                IndexError, KeyError, zipfile.BadZipFile, zlib.error) as e:
            raise DataError(f"{path}: cannot unpickle {pickles[0]} ({type(e).__name__}: {e})") from None


def _tdmpc2_chunk(path):
    """Checks one chunk's keys, dtypes and shapes; returns its arrays (memory-mapped)."""
    obj = load_pt(path)
    td = obj._tensordict if isinstance(obj, _TensorDictStub) else obj
    if not isinstance(td, dict):
        raise DataError(f"{path}: holds a {type(obj).__name__}, expected a TensorDict")
    spec = {"obs": (3, "f"), "action": (3, "f"), "reward": (2, "f"), "task": (2, "iu")}
    rows = None
    for key, (rank, kinds) in spec.items():
        a = td.get(key)
        if not isinstance(a, np.ndarray):
            raise DataError(f"{path}: missing key '{key}' (has {sorted(td)})")
        if a.ndim != rank or a.dtype.kind not in kinds:
            raise DataError(f"{path}: key '{key}' has shape {a.shape} dtype {a.dtype}, expected rank {rank}")
        rows = a.shape[0] if rows is None else rows
        if a.shape[:2] != (rows, TDMPC2_LEN):
            raise DataError(f"{path}: key '{key}' has shape {a.shape}, expected [{rows}, {TDMPC2_LEN}, ...]")
    return {k: td[k] for k in spec}


def _tdmpc2_row(path, td, n):
    where = f"{path}: row {n}"
    tasks = td["task"][n]
    if (tasks != tasks[0]).any():
        raise DataError(f"{where}: key 'task' changes along the row ({np.unique(tasks).tolist()})")
    task = int(tasks[0])
    if not 0 <= task < TDMPC2_TASKS:
        raise DataError(f"{where}: key 'task' is {task}, outside [0, {TDMPC2_TASKS})")
    obs, actions, rewards = td["obs"][n], td["action"][n, 1:], td["reward"][n, 1:]
    for key, x in (("obs", obs), ("action", actions), ("reward", rewards)):
        _finite(where, key, x)
    terminated = np.zeros(len(rewards), np.uint8)
    return Episode(path, f"row {n}", task, obs.astype(np.float32), actions.astype(np.float32),
                   rewards.astype(np.float64), terminated, _last_truncated(terminated))


def _tdmpc2_paths(source):
    if os.path.isfile(source):
        return [source]
    if not os.path.isdir(source):
        raise DataError(f"{source}: no such file or directory")
    chunks = {}
    for name in os.listdir(source):
        m = re.fullmatch(r"chunk_(\d+)\.pt", name)
        if m:
            chunks[int(m.group(1))] = os.path.join(source, name)
    if not chunks:
        raise DataError(f"{source}: no chunk_*.pt files")
    return [chunks[i] for i in sorted(chunks)]


def read_tdmpc2(source):
    """TD-MPC2 MT80 chunks (notes, "TD-MPC2 MT80"): row n of a chunk is one episode of
    100 transitions t = (obs[n, t], action[n, t+1], reward[n, t+1], obs[n, t+1]); index 0
    of action and reward is filler and dropped; no terminations, the last is truncated."""
    chunks = [(path, _tdmpc2_chunk(path)) for path in _tdmpc2_paths(source)]
    widths = {(td["obs"].shape[2], td["action"].shape[2]) for _, td in chunks}
    if len(widths) != 1:
        raise DataError(f"{source}: chunks disagree on the padded (obs, action) widths {sorted(widths)}")
    (obs_dim, action_dim), = widths
    total = sum(len(td["task"]) for _, td in chunks)
    meta = _meta("tdmpc2", source, obs_dim, action_dim, total, tasks=TDMPC2_TASKS)
    return meta, (_tdmpc2_row(path, td, n) for path, td in chunks for n in range(len(td["task"])))


# ----------------------------------------------------------------------------- command line


def open_dataset(fmt, source, relabel_source=None, relabel_name=None):
    """(META header, iterator of Episode) for one dataset; checks that need the whole
    dataset's layout run here, per-episode checks as the iterator advances."""
    if fmt == "minari":
        return read_minari(source)
    if fmt == "exorl":
        return read_exorl(source, relabel_source, relabel_name)
    if fmt == "tdmpc2":
        return read_tdmpc2(source)
    raise DataError(f"unknown format {fmt!r}")


def parse(argv=None):
    ap = argparse.ArgumentParser(prog="python -m successrl_sim.datasets", description=__doc__.split("\n")[0])
    ap.add_argument("--format", required=True, choices=["minari", "exorl", "tdmpc2"])
    ap.add_argument("--source", required=True, help="dataset directory or file")
    ap.add_argument("--relabel-source", choices=["dmc"], help="exorl: simulator that relabels rewards")
    ap.add_argument("--relabel-name", help="exorl: dm_control domain/task or a TD-MPC2 custom task name")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse(argv)
    out = open(sys.stdout.fileno(), "wb", buffering=1 << 20, closefd=False)
    # Libraries may print to stdout; the frames own it, so route prints to stderr.
    sys.stdout = sys.stderr
    try:
        meta, episodes = open_dataset(args.format, args.source, args.relabel_source, args.relabel_name)
        write_stream(out, meta, episodes)
    except DataError as e:
        out.flush()
        print(f"successrl_sim.datasets: {e}", file=sys.stderr, flush=True)
        return 2
    except BrokenPipeError:
        print("successrl_sim.datasets: the reader closed stdout", file=sys.stderr, flush=True)
        return 2
    except Exception:
        traceback.print_exc()
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
