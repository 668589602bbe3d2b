"""The bridge's wire format, shared by the server and the tests.

Little-endian binary frames over the child's stdin/stdout (stderr is free for logs):

* hello (child → parent, once): ``b"SRL1"``, ``u32 obs_dim``, ``u32 action_dim``.
* reset: ``b"R"``, ``u64 seed`` → ``u8 0``, ``f32[obs_dim]`` observation.
* reset and record: ``b"V"``, ``u64 seed``, ``u32 length``, UTF-8 path → the answer of a
  reset. Only for a child started with ``--render WIDTHxHEIGHT``. The child renders the
  state after the reset and after every step of this episode (``steps + 1`` frames) and,
  before it answers the step that ends the episode (terminated or truncated), writes them
  to ``PATH`` as MP4 (through ``PATH.partial``, renamed when complete). No pixels cross
  the pipe; a reset or quit before the episode ends drops the recording.
* step: ``b"S"``, ``f32[action_dim]`` action in [-1, 1] → ``u8 0``, ``f64 reward``,
  ``u8 flags`` (bit 0 terminated, bit 1 truncated, bit 2 success), ``f32[obs_dim]``.
* quit: ``b"Q"`` → the child exits with status 0.
* any failure: ``u8 1``, ``u32 length``, UTF-8 message; the child then exits with status 3.

The Rust side is `deep/src/env/bridge.rs`; keep the two in step.
"""

import struct

MAGIC = b"SRL1"
RESET = b"R"
RECORD = b"V"
STEP = b"S"
QUIT = b"Q"
OK = 0
ERROR = 1
TERMINATED = 1
TRUNCATED = 2
SUCCESS = 4

HELLO = struct.Struct("<4sII")
SEED = struct.Struct("<Q")
LENGTH = struct.Struct("<I")
STEP_HEAD = struct.Struct("<BdB")
ERROR_HEAD = struct.Struct("<BI")
