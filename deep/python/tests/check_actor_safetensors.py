"""Recomputes a run's deterministic actions from `actor.safetensors` with numpy alone and
compares them with the Rust actor's (deep/tests/logsinks.rs writes both).

Run: python deep/python/tests/check_actor_safetensors.py ACTOR.safetensors CASES.json
(CASES.json: {"obs": [[...], ...], "actions": [[...], ...]}; exit code 1 on a mismatch)
"""

import json
import sys

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file


# The loader of the book ("The deep runner", "The actor as safetensors"), line for line.
def load_actor(path):
    w = load_file(path)
    with safe_open(path, framework="np") as f:
        meta = f.metadata()
    eps, blocks = np.float32(meta["layer_norm_eps"]), int(meta["residual_blocks"])
    lin = lambda x, n: x @ w[n + ".weight"].T + w[n + ".bias"]
    ln = lambda x, n: (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + eps) * w[n + ".weight"] + w[n + ".bias"]
    def act(obs):  # [B, obs_dim] float32 -> deterministic action tanh(mean) [B, action_dim]
        h = np.maximum(ln(lin(obs, "trunk.0"), "trunk.0.norm"), 0)
        for k in range(1, blocks + 1):
            h = h + ln(lin(np.maximum(ln(lin(h, f"trunk.{k}.fc1"), f"trunk.{k}.norm1"), 0), f"trunk.{k}.fc2"), f"trunk.{k}.norm2")
        return np.tanh(lin(h, "mean"))
    return act, meta


def main(actor_path, cases_path):
    act, meta = load_actor(actor_path)
    with open(cases_path) as f:
        cases = json.load(f)
    obs = np.asarray(cases["obs"], dtype=np.float32)
    want = np.asarray(cases["actions"], dtype=np.float32)
    problems = []
    for key, value in [("obs_dim", obs.shape[1]), ("action_dim", want.shape[1])]:
        if int(meta[key]) != value:
            problems.append(f"metadata {key} = {meta[key]}, the cases have {value}")
    for key, value in [("activation", "relu"), ("output_squashing", "tanh"),
                       ("layer_norm", "true"), ("observation_normalisation", "none")]:
        if meta.get(key) != value:
            problems.append(f"metadata {key} = {meta.get(key)!r}, this reader implements {value!r}")
    got = act(obs)
    if got.dtype != np.float32:
        problems.append(f"the forward pass ran in {got.dtype}, not float32")
    diff = float(np.max(np.abs(got - want)))
    print(f"{len(obs)} observations, max |numpy - rust| = {diff:.3g}")
    if not diff < 1e-5:
        problems.append(f"max abs difference {diff} is not below 1e-5")
    if np.allclose(want, 0, atol=1e-3):
        problems.append("the Rust actions are all near 0: the comparison would prove little")
    for p in problems:
        print("FAIL:", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
