"""Writes `chunk_0.pt`: a tiny TD-MPC2 MT80 chunk laid out as TD-MPC2 stores its data
(a `tensordict.TensorDict` with batch size [N, 101], saved by `torch.save`; see
TD-MPC2's tdmpc2/common/buffer.py for the layout).

Run: .venv-torch/bin/python deep/tests/data/tdmpc2/make_chunk.py   (needs torch + tensordict)

Keys: ``obs`` f32 [6, 101, 39], ``action`` f32 [6, 101, 6], ``reward`` f32 [6, 101],
``task`` int32 [6, 101]. Rows n (task index in TASK_SET['mt80'], native widths obs/action):

    n=0  task 0   walker-stand          24 / 6
    n=1  task 7   pendulum-swingup       3 / 1
    n=2  task 30  mw-assembly           39 / 4
    n=3  task 65  mw-reach              39 / 4
    n=4  task 20  walker-run-backwards  24 / 6
    n=5  task 12  cup-catch              8 / 2

Values (every one exactly representable in f32, so another language can recompute them):

    obs[n, t, j]    = n*1000 + t + j/64          for j < native obs width, else 0
    action[n, t, k] = ((n + t + k) % 17)/8 - 1   for k < native action width, else 0  (t >= 1)
    reward[n, t]    = n + t/128                                                     (t >= 1)
    action[n, 0, :] = reward[n, 0] = NaN         (TD-MPC2's filler at index 0)
    task[n, t]      = the row's task index        for every t

so transition t (0..99) of row n is (obs[n, t], action[n, t+1], reward[n, t+1], obs[n, t+1]).
"""

import argparse
import os

import torch
from tensordict import TensorDict

ROWS = [(0, 24, 6), (7, 3, 1), (30, 39, 4), (65, 39, 4), (20, 24, 6), (12, 8, 2)]
OBS_MAX, ACT_MAX, LEN = 39, 6, 101


def build(n_rows=len(ROWS)):
    """The fixture's rows; more rows (the import benchmark) cycle through ROWS."""
    obs = torch.zeros(n_rows, LEN, OBS_MAX)
    action = torch.zeros(n_rows, LEN, ACT_MAX)
    reward = torch.zeros(n_rows, LEN)
    task = torch.zeros(n_rows, LEN, dtype=torch.int32)
    t = torch.arange(LEN, dtype=torch.float64)
    for n in range(n_rows):
        index, obs_w, act_w = ROWS[n % len(ROWS)]
        j = torch.arange(obs_w, dtype=torch.float64)
        obs[n, :, :obs_w] = (n * 1000 + t[:, None] + j[None, :] / 64).float()
        k = torch.arange(act_w)
        steps = torch.arange(LEN)
        action[n, :, :act_w] = (((n + steps[:, None] + k[None, :]) % 17).double() / 8 - 1).float()
        reward[n] = (n + t / 128).float()
        task[n] = index
    action[:, 0] = float("nan")
    reward[:, 0] = float("nan")
    return TensorDict(
        {"obs": obs, "action": action, "reward": reward, "task": task}, batch_size=[n_rows, LEN]
    )


if __name__ == "__main__":
    # No arguments: the fixture. `--rows N --out PATH`: a larger chunk of the same kind
    # (BENCHMARKS.md, dataset import).
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=len(ROWS))
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "chunk_0.pt"))
    args = ap.parse_args()
    path = args.out
    torch.save(build(args.rows), path)
    print(f"wrote {path} ({os.path.getsize(path)} bytes)")
