"""Checks for deep/python/metaworld_versions.py, the v2/v3 comparison of the suites
chapter, on the installed Meta-World (v3) alone: every MT80 task has its scripted policy;
episodes recorded and replayed in the same version agree exactly, both from the stored
physics state and open loop (so the differences the comparison reports between versions
are the versions', not the replay's); a comparison against a changed recording reports
the change; bad task names and missing recordings are one-line errors.

Run: MUJOCO_GL=disable python deep/python/tests/test_metaworld_versions.py
"""

import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

import numpy as np  # noqa: E402

import metaworld_versions as mv  # noqa: E402
from checks import run  # noqa: E402

SCRIPT = os.path.join(HERE, "..", "metaworld_versions.py")


def check_every_task_has_a_policy():
    for name in mv.TASKS:
        mv.policy_for(3, name)
    assert len(mv.TASKS) == 50 and len(set(mv.TASKS)) == 50


def check_same_version_replay_is_exact():
    for name in ("reach", "pick-place"):
        data = mv.record(3, name, episodes_per_noise=1, seed=1)
        assert data["obs"].shape == (len(mv.NOISE), mv.STEPS + 1, 39), data["obs"].shape
        row = mv.replay(3, name, data)
        assert row["transitions"] == len(mv.NOISE) * mv.STEPS
        assert row["reward_max_abs_diff"] <= 1e-9, row
        assert row["rewards_equal_1e-6"] == 1.0 and row["success_flags_equal"] == 1.0, row
        assert row["reset_obs_max_abs_diff"] == 0.0, row
        assert row["open_loop_obs_max_abs_diff"] == 0.0, row
        assert abs(row["return_v2_mean"] - row["return_v3_mean"]) <= 1e-9 * row["return_v2_mean"], row
        assert row["episode_success_v2"] == row["episode_success_v3"], row


def check_a_changed_recording_is_reported():
    data = mv.record(3, "reach", episodes_per_noise=1, seed=2)
    data["reward"] = data["reward"] + 0.5
    data["success"] = ~data["success"]
    row = mv.replay(3, "reach", data)
    assert abs(row["reward_max_abs_diff"] - 0.5) < 1e-9, row
    assert abs(row["reward_mean_abs_diff"] - 0.5) < 1e-9, row
    assert row["success_flags_equal"] == 0.0, row


def check_bad_input_is_one_line():
    with tempfile.TemporaryDirectory() as d:
        with open(os.path.join(d, "push.npz"), "w") as f:
            f.write("not an archive")
        for args, fragment in (
            (["replay", "--data", d, "--csv", os.path.join(d, "x.csv"), "--tasks", "no-such"], "'no-such'"),
            (["replay", "--data", d, "--csv", os.path.join(d, "x.csv"), "--tasks", "reach"], "no recording of task reach"),
            (["replay", "--data", d, "--csv", os.path.join(d, "x.csv"), "--tasks", "push"], "not a recording"),
            (["replay", "--data", d, "--csv", os.path.join(d, "x.csv"), "--tasks"], "names no task"),
            (["record", "--out", d, "--episodes", "0", "--tasks", "reach"], "at least 1 episode"),
        ):
            p = subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True)
            lines = p.stderr.strip().splitlines()
            assert p.returncode != 0 and len(lines) == 1 and fragment in lines[0], (args, p.stderr)
        assert not os.path.exists(os.path.join(d, "x.csv"))


def main():
    np.seterr(all="ignore")
    return run(
        [
            check_every_task_has_a_policy,
            check_same_version_replay_is_exact,
            check_a_changed_recording_is_reported,
            check_bad_input_is_one_line,
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
