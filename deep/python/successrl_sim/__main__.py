"""Serves one environment over stdin/stdout in the binary format of `protocol.py`.

    python -m successrl_sim --source dmc --name walker/run --episode-steps 1000

Started by the Rust runner (`deep/src/env/bridge.rs`), one process per environment.
``--render WIDTHxHEIGHT`` sets up offscreen rendering (``MUJOCO_GL`` must name a working
backend) so that a ``record`` reset can save its episode as a video (`render.py`).
``--fault KIND:STEP`` makes the child misbehave at a given step so the runner's handling
of crashes (``crash``), hangs (``hang``), non-finite outputs (``nan``) and broken
frames (``garbage``) can be tested against a real child. ``--collect-minari`` /
``--collect-exorl`` also record what is served as a dataset (see `collect.py`).

A user's own environment (`own.py`) is ``--source own-gymnasium --name ID`` or ``--source
own-python --name MODULE:CLASS``, with ``--env-module`` imported first and
``--episode-steps 0`` for the env's own length; ``--describe`` prints its facts as one JSON
line (or ``{"error": ...}`` with a one-line reason) instead of serving it.
"""

import argparse
import io
import json
import os
import select
import sys
import time
import traceback

os.environ.setdefault("MUJOCO_GL", "disable")

try:
    import numpy as np  # noqa: E402

    from . import collect  # noqa: E402
    from . import own  # noqa: E402
    from . import protocol as p  # noqa: E402
    from .sources import make  # noqa: E402
except ImportError as e:
    # A partial environment: one line the runner reports (it names the interpreter), not
    # a traceback.
    print(f"successrl_sim: cannot import {e.name or e}: {' '.join(str(e).split())}",
          file=sys.stderr, flush=True)
    sys.exit(4)


def parse():
    ap = argparse.ArgumentParser(prog="successrl_sim")
    ap.add_argument("--source", required=True)
    ap.add_argument("--name", required=True)
    ap.add_argument("--episode-steps", type=int, required=True)
    ap.add_argument("--action-repeat", type=int, default=1)
    ap.add_argument("--fault", default=None, help="crash|hang|nan|garbage:STEP")
    ap.add_argument("--env-module", default=None, help="imported before an own env is built")
    ap.add_argument("--describe", action="store_true", help="print the env's facts as JSON")
    ap.add_argument("--render", default=None, help="WIDTHxHEIGHT of recorded frames")
    collect.add_args(ap)
    return ap.parse_args()


# A request that comes within this many seconds is read without sleeping: on virtual
# machines waking a sleeping process costs more than a simulator step (see the Rust
# side, deep/src/env/pipe.rs).
SPIN = 500e-6


class Requests:
    """Reads the parent's requests from a non-blocking stdin, spinning before sleeping."""

    def __init__(self, fd):
        self.fd = fd
        os.set_blocking(fd, False)
        # A raw FileIO returns None when nothing is there (no exception per poll).
        self.raw = io.FileIO(fd, "rb", closefd=False)
        self.buf = bytearray()

    def read(self, n):
        start = None
        while len(self.buf) < n:
            chunk = self.raw.read(65536)
            if chunk is None:
                if start is None:
                    start = time.perf_counter()
                if time.perf_counter() - start > SPIN:
                    select.select([self.fd], [], [])
                else:
                    os.sched_yield()  # lets other work on this core run while we poll
                continue
            if not chunk:
                sys.exit(0)  # the parent closed the pipe: nothing left to serve
            self.buf += chunk
        data = bytes(self.buf[:n])
        del self.buf[:n]
        return data


def summary(e):
    """An exception as one line: its type, message and the innermost frame."""
    frame = traceback.extract_tb(e.__traceback__)[-1]
    return f"{own.one_line(e)} (at {frame.filename}:{frame.lineno})"


def fail(out, message, e=None):
    """Reports `message` (one line; with `e`, its summary appended and its traceback on
    stderr, which the runner keeps in its log) and exits."""
    if e is not None:
        traceback.print_exception(e, file=sys.stderr)
        sys.stderr.flush()
        message = f"{message}: {summary(e)}"
    body = message.encode()
    out.write(p.ERROR_HEAD.pack(p.ERROR, len(body)) + body)
    out.flush()
    sys.exit(3)


def checked(obs, dim):
    if obs.dtype != np.float32 or obs.ndim != 1 or not obs.flags.c_contiguous:
        obs = np.ascontiguousarray(obs, dtype="<f4").ravel()
    if obs.size != dim:
        raise ValueError(f"observation has {obs.size} values, the env declared {dim}")
    return obs


def inject(kind, out):
    if kind == "crash":
        print("successrl_sim: deliberate crash (--fault)", file=sys.stderr, flush=True)
        os._exit(7)
    if kind == "hang":
        print("successrl_sim: deliberate hang (--fault)", file=sys.stderr, flush=True)
        time.sleep(3600)
    if kind == "garbage":
        out.write(b"\x09garbage")
        out.flush()
        time.sleep(3600)


OWN = {"own-gymnasium": "gymnasium", "own-python": "python"}


def build(args):
    if args.source in OWN:
        return own.Own(OWN[args.source], args.name, args.episode_steps, args.env_module)
    return make(args.source, args.name, args.episode_steps, args.action_repeat)


def describe(args, out):
    """One JSON line: the env's facts, or the one-line reason it cannot be served."""
    try:
        env = build(args)
        facts = env.describe() if hasattr(env, "describe") else {
            "obs_dim": env.obs_dim, "action_dim": env.action_dim,
            "max_episode_steps": args.episode_steps}
    except own.Refused as e:
        facts = {"error": str(e)}
    except Exception as e:  # the user's code: its error and where it happened
        facts = {"error": summary(e)}
    out.write((json.dumps(facts) + "\n").encode())
    out.flush()


def main():
    args = parse()
    if args.describe:
        out = sys.stdout.buffer
        sys.stdout = sys.stderr
        describe(args, out)
        return
    fault_kind, fault_step = None, -1
    if args.fault:
        fault_kind, step = args.fault.split(":")
        fault_step = int(step)
    inp, out = Requests(sys.stdin.fileno()), sys.stdout.buffer
    # Simulators may print to stdout; the frames own it, so route prints to stderr.
    sys.stdout = sys.stderr
    try:
        env = build(args)
        hook = collect.make_hook(args, env)
        recorder = None
        if args.render:
            width, height = (int(v) for v in args.render.split("x"))
            recorder = env.recorder(width, height)
    except Exception as e:
        fail(out, f"constructing {args.source}:{args.name} failed", e)
    out.write(p.HELLO.pack(p.MAGIC, env.obs_dim, env.action_dim))
    out.flush()
    steps = 0
    while True:
        op = inp.read(1)
        try:
            if op in (p.RESET, p.RECORD):
                (seed,) = p.SEED.unpack(inp.read(p.SEED.size))
                path = None
                if op == p.RECORD:
                    (length,) = p.LENGTH.unpack(inp.read(p.LENGTH.size))
                    path = inp.read(length).decode()
                    if recorder is None:
                        raise ValueError("asked to record, but started without --render")
                if recorder is not None:
                    recorder.discard()
                obs = checked(env.reset(seed), env.obs_dim)
                hook.reset(obs)
                if path is not None:
                    recorder.start(path)
                    recorder.frame()
                out.write(bytes([p.OK]) + obs.tobytes())
            elif op == p.STEP:
                action = np.frombuffer(inp.read(4 * env.action_dim), "<f4")
                steps += 1
                if steps == fault_step and fault_kind != "nan":
                    inject(fault_kind, out)
                obs, reward, terminated, truncated, success = env.step(action)
                if steps == fault_step:
                    reward = float("nan")
                flags = (
                    (p.TERMINATED if terminated else 0)
                    | (p.TRUNCATED if truncated else 0)
                    | (p.SUCCESS if success else 0)
                )
                obs = checked(obs, env.obs_dim)
                hook.step(action, obs, reward, terminated, truncated)
                if recorder is not None and recorder.active:
                    recorder.frame()
                    if terminated or truncated:
                        recorder.finish()
                out.write(p.STEP_HEAD.pack(p.OK, reward, flags) + obs.tobytes())
            elif op == p.QUIT:
                hook.quit()
                if recorder is not None:
                    recorder.close()
                return
            else:
                fail(out, f"unknown request byte {op!r}")
        except Exception as e:
            fail(out, f"{args.source}:{args.name} at step {steps}", e)
        out.flush()


if __name__ == "__main__":
    main()
