"""Reads a run's TensorBoard events (RUN/tb) with TensorBoard's own reader and checks them
against RUN/metrics.csv: every numeric column is one scalar tag (`eval_return` ->
`eval/return`, `critic_loss` -> `train/critic_loss`, `wall_seconds` ->
`time/wall_seconds`, `phase` -> `train/online`), each step once, in order, with the CSV's
value as float32 (`wall_seconds`: the CSV's 3 decimals); NaN cells are not logged.

Run: python deep/python/tests/check_tensorboard.py RUN [--expect-duplicates]
`--expect-duplicates` reads with TensorBoard's purging of orphaned steps turned off and
checks that some step is then seen twice (the run holds a resumed kill).
Exit code 1 on failure.
"""

import csv
import math
import os
import sys

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def tag(column):
    if column == "wall_seconds":
        return "time/wall_seconds"
    if column == "phase":
        return "train/online"
    if column.startswith("eval_"):
        return "eval/" + column[len("eval_"):]
    return "train/" + column


def read(run, purge):
    acc = EventAccumulator(os.path.join(run, "tb"), size_guidance={"scalars": 0},
                           purge_orphaned_data=purge)
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def main(run, *flags):
    with open(os.path.join(run, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    columns = [c for c in rows[0] if c != "step"]
    if "--expect-duplicates" in flags:
        scalars = read(run, purge=False)
        steps = [s for s, _ in scalars["eval/return"]]
        dup = len(steps) != len(set(steps))
        print(f"without purging: eval/return at steps {steps}")
        return 0 if dup else 1
    scalars = read(run, purge=True)
    problems = []
    extra = set(scalars) - {tag(c) for c in columns}
    if extra:
        problems.append(f"tags with no metrics.csv column: {sorted(extra)}")
    for c in columns:
        want = []
        for r in rows:
            v = 1.0 if r[c] == "online" else 0.0 if r[c] == "offline" else float(r[c])
            if not math.isnan(v):
                want.append((int(r["step"]), v))
        got = scalars.get(tag(c), [])
        if [s for s, _ in got] != [s for s, _ in want]:
            problems.append(f"{tag(c)}: steps {[s for s, _ in got]}, metrics.csv has "
                            f"{[s for s, _ in want]}")
            continue
        for (step, g), (_, w) in zip(got, want):
            ok = abs(g - w) <= 5e-4 if c == "wall_seconds" else np.float32(w) == np.float32(g)
            if not ok:
                problems.append(f"{tag(c)} at step {step}: {g}, metrics.csv has {w}")
    n = sum(len(v) for v in scalars.values())
    print(f"{len(scalars)} tags, {n} scalars, {len(rows)} metrics rows")
    for p in problems:
        print("FAIL:", p)
    return 1 if problems or not rows else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
