"""The bridge's wire format, shared by the server and the tests.

Little-endian binary frames over the child's stdin/stdout (stderr is free for logs):

* hello (child → parent, once): ``b"SRL1"``, ``u32 obs_dim``, ``u32 action_dim``.
* reset: ``b"R"``, ``u64 seed`` → ``u8 0``, ``f32[obs_dim]`` observation.
* step: ``b"S"``, ``f32[action_dim]`` action in [-1, 1] → ``u8 0``, ``f64 reward``,
  ``u8 flags`` (bit 0 terminated, bit 1 truncated, bit 2 success), ``f32[obs_dim]``.
* quit: ``b"Q"`` → the child exits with status 0.
* any failure: ``u8 1``, ``u32 length``, UTF-8 message; the child then exits with status 3.

The Rust side is `deep/src/env/bridge.rs`; keep the two in step.
"""

import struct

MAGIC = b"SRL1"
RESET = b"R"
STEP = b"S"
QUIT = b"Q"
OK = 0
ERROR = 1
TERMINATED = 1
TRUNCATED = 2
SUCCESS = 4

HELLO = struct.Struct("<4sII")
SEED = struct.Struct("<Q")
STEP_HEAD = struct.Struct("<BdB")
ERROR_HEAD = struct.Struct("<BI")
