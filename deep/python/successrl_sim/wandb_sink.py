"""The Weights & Biases sink of a training run (`log.wandb` / `successrl train --wandb`).

Started by the Rust runner (`deep/src/sinks/wandb.rs`), which writes one JSON object per
line on stdin:

    {"init": {"id": ..., "name": ..., "dir": RUN, "config": {...}, "resume_step": N|null}}
    {"step": 2000, "log": {"eval/return": -151.2, "train/critic_loss": 0.41, ...}}
    ...

and closes stdin at the end of the run. W&B reads its own settings from the environment
(`WANDB_PROJECT`, `WANDB_NAME`, `WANDB_MODE=offline`, `WANDB_API_KEY`, ...); the project
defaults to `successrl` and the name to the run directory's. A resumed run continues the
same W&B run (`resume="allow"` on the id kept in `RUN/wandb-id`); W&B ignores steps at or
below the last one it has, so after a kill the re-logged steps keep their first values.

With ``SUCCESSRL_WANDB_FAKE=PATH`` the lines are appended to PATH instead (no `wandb`
needed): the runner's tests check the protocol that way.
"""

import json
import os
import sys


def main():
    fake = os.environ.get("SUCCESSRL_WANDB_FAKE")
    if fake:
        with open(fake, "a") as out:
            for line in sys.stdin:
                json.loads(line)  # a malformed line is a bug of the runner: fail loudly
                out.write(line)
                out.flush()
        return
    run = None
    for line in sys.stdin:
        msg = json.loads(line)
        if "init" in msg:
            import wandb

            init = msg["init"]
            run = wandb.init(
                project=os.environ.get("WANDB_PROJECT") or "successrl",
                name=os.environ.get("WANDB_NAME") or init["name"],
                id=init["id"],
                resume="allow",
                dir=init["dir"],
                config=init["config"],
            )
        elif run is not None:
            run.log(msg["log"], step=msg["step"])
    if run is not None:
        run.finish()


if __name__ == "__main__":
    main()
