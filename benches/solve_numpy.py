"""Reference timing for `successrl bench solve`: numpy.linalg.solve on the same system.

Usage: solve_numpy.py A.f64 B.f64 X_OUT.f64 N REPS
Reads the row-major N×N matrix and right-hand side written by the Rust bench (raw
little-endian f64), times REPS solves, writes the solution, prints JSON timings.
"""

import json
import sys
import time

import numpy as np


def blas_info() -> str:
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "threadpoolctl not installed"
    parts = [
        f"{p.get('internal_api')} {p.get('version')} {p.get('architecture')}, {p.get('num_threads')} threads"
        for p in threadpool_info()
        if p.get("user_api") == "blas"
    ]
    return "; ".join(parts) or "no BLAS found"


def main() -> None:
    a_path, b_path, x_path, n, reps = sys.argv[1:6]
    n, reps = int(n), int(reps)
    a = np.fromfile(a_path, dtype="<f8").reshape(n, n)
    b = np.fromfile(b_path, dtype="<f8")
    times = []
    x = None
    for _ in range(reps):
        start = time.perf_counter()
        x = np.linalg.solve(a, b)
        times.append(time.perf_counter() - start)
    x.astype("<f8").tofile(x_path)
    times.sort()
    print(json.dumps({"median_s": times[len(times) // 2], "numpy": np.__version__, "blas": blas_info()}))


if __name__ == "__main__":
    main()
