#!/usr/bin/env python3
"""Kernels per update and their GPU time, by phase and by kind, from an Nsight Compute
profile of eager updates (`benches/gpu_count.sh`): the update's phases are cut by the
marker kernels that `SUCCESSRL_PHASE_MARKS=1` launches (deep/src/phase_marks.rs; a
marker's grid is its phase's number), and each kernel's kind is read off its name.

    gpu_count.py PROFILE.csv [--markdown]
    gpu_count.py --torch KERNELS.json

PyTorch's side: KERNELS.json is `benches/update_torch.py --profile N --profile-out` output
(torch.profiler's per-kernel launches and GPU time per update, graph replays included),
tabled by the same kinds (inductor's fused kernels are `triton_*`: a `layer_norm` in the
name counts as LayerNorm, `triton_red_`/`triton_per_` as reductions).

PROFILE.csv is `ncu --csv --page raw --metrics gpu__time_duration.sum` output. The last
complete update (from one critic-loss mark to the next) is counted; the markers
themselves are not. Kernel durations are ncu's, each kernel alone on the GPU (no overlap,
no launch gaps): their sum is the update's kernel time, not its wall time.
"""
import csv
import re
import sys
from collections import Counter, defaultdict

PHASES = {1: "critic loss", 2: "critic backward", 3: "critic step", 4: "actor loss",
          5: "actor backward", 6: "actor step", 7: "temperature", 8: "polyak", 9: "outputs"}

# First match wins; the names are CubeCL's (burn-cubecl, cubek), cuBLASLt's and the
# project's. cuBLASLt's kernels on Hopper are `nvjet_*` and, at D4RL's small shapes, one
# named `Kernel2` (it appears only in profiles with the cuBLASLt dense layers, one launch
# per product). The project's multi-tensor optimiser kernels are `successrl_multi_tensor_*`.
KINDS = [
    ("optimiser", re.compile(r"multi_tensor", re.I)),
    ("products", re.compile(r"matmul|gemm|mma|cmma|nvjet|cutlass|^Kernel2$", re.I)),
    ("layer norm", re.compile(r"layer_norm|^forward_kernel|^backward_kernel", re.I)),
    # f32 -> bf16 conversions on both sides: CubeCL's `cast_element_*`, Inductor's pointwise
    # `_to_copy`, ATen's bf16 `direct_copy_kernel_cuda` (autocast's weight casts).
    ("casts", re.compile(r"^cast_|^triton_poi_fused__to_copy|direct_copy_kernel_cuda.*BFloat16")),
    # cuBLASLt's `globalKernelBgrad*` is the bias-gradient column sum of its BGRAD epilogues.
    ("reductions", re.compile(r"reduce|sum|mean|prod|argm|max_dim|min_dim|bgrad|"
                              r"^triton_(red|per)_", re.I)),
    ("copies, layout", re.compile(r"copy|contiguous|untile|slice|cat|gather|scatter|select|"
                                  r"repeat|expand|permute|transpose|into_", re.I)),
    ("random", re.compile(r"random|normal|uniform|bernoulli", re.I)),
    ("element-wise", re.compile(r".")),
]


def kind(name):
    return next(k for k, r in KINDS if r.search(name))


def read(path):
    with open(path, newline="") as f:
        lines = [l for l in f if l.startswith('"')]  # ncu prints notes before the table
    rows = list(csv.DictReader(lines))
    name_col = next(c for c in rows[0] if c.strip() == "Kernel Name")
    time_col = next(c for c in rows[0] if "gpu__time_duration" in c)
    # The row after the header gives each column's unit.
    scale = {"nsecond": 1.0, "ns": 1.0, "usecond": 1e3, "us": 1e3, "msecond": 1e6, "ms": 1e6}
    unit = next((scale[r[time_col]] for r in rows if r[time_col] in scale), 1.0)
    kernels = []
    for r in rows:
        try:
            t = float(r[time_col].replace(",", "")) * unit
        except ValueError:
            continue  # the units row
        grid = re.findall(r"\d+", r.get("Grid Size", ""))
        kernels.append((int(r["ID"]), r[name_col], int(grid[0]) if grid else 0, t))
    kernels.sort()
    return kernels


def update(kernels):
    """The kernels of the last complete update, each with its phase."""
    marks = [i for i, k in enumerate(kernels) if "phase_mark" in k[1]]
    starts = [i for i in marks if kernels[i][2] == 1]
    if len(starts) < 2:
        sys.exit(f"fewer than two critic-loss marks ({len(starts)}): was "
                 "SUCCESSRL_PHASE_MARKS=1 set, and two updates profiled?")
    a, b = starts[-2], starts[-1]
    phase, out = 1, []
    for _, name, grid, t in kernels[a:b]:
        if "phase_mark" in name:
            phase = grid
            continue
        out.append((PHASES.get(phase, str(phase)), kind(name), name, t))
    return out


def torch_table(path):
    """PyTorch's kernels per update by kind, from update_torch.py's --profile-out."""
    import json
    with open(path) as f:
        rows = json.load(f)["kernels"]
    by_kind = defaultdict(lambda: [0.0, 0.0])
    for r in rows:
        k = by_kind[kind(r["name"])]
        k[0] += r["launches"]
        k[1] += r["us"]
    n, t = sum(k[0] for k in by_kind.values()), sum(k[1] for k in by_kind.values())
    print(f"pytorch kernels per update: {n:.0f}; kernel time {t:.1f} us")
    for k, _ in KINDS:
        if k in by_kind:
            print(f"{k:<16} {by_kind[k][0]:>7.0f} kernels {by_kind[k][1]:>9.1f} us")
    print("largest by time:")
    for r in rows[:20]:
        print(f"  {r['launches']:>5.0f} x {r['us']:>8.1f} us  {kind(r['name']):<14} {r['name'][:90]}")


def main():
    if sys.argv[1:2] == ["--torch"]:
        return torch_table(sys.argv[2])
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    md = "--markdown" in sys.argv
    ks = update(read(args[0]))
    total_n, total_t = len(ks), sum(k[3] for k in ks) / 1e3
    by_phase, by_kind = defaultdict(lambda: [0, 0.0]), defaultdict(lambda: [0, 0.0])
    cross = defaultdict(lambda: [0, 0.0])
    for p, k, _, t in ks:
        for d, key in ((by_phase, p), (by_kind, k), (cross, (p, k))):
            d[key][0] += 1
            d[key][1] += t / 1e3
    print(f"kernels per update: {total_n}; kernel time {total_t:.1f} us")
    kinds = [k for k, _ in KINDS if k in by_kind]
    if md:
        print("| phase | kernels | µs | " + " | ".join(kinds) + " |")
        print("| --- | --- | --- | " + " | ".join("---" for _ in kinds) + " |")
    for p in list(PHASES.values()):
        if p not in by_phase:
            continue
        n, t = by_phase[p]
        cells = [f"{cross[(p, k)][0]} / {cross[(p, k)][1]:.0f}" for k in kinds]
        if md:
            print(f"| {p} | {n} | {t:.0f} | " + " | ".join(cells) + " |")
        else:
            print(f"{p:<16} {n:>5} kernels {t:>9.1f} us   " +
                  "  ".join(f"{k}: {c}" for k, c in zip(kinds, cells)))
    cells = [f"**{by_kind[k][0]} / {by_kind[k][1]:.0f}**" for k in kinds]
    if md:
        print(f"| **all** | **{total_n}** | **{total_t:.0f}** | " + " | ".join(cells) + " |")
    else:
        for k in kinds:
            print(f"{k:<16} {by_kind[k][0]:>5} kernels {by_kind[k][1]:>9.1f} us")
    print("most frequent names:")
    for (name, k), c in Counter((n, k) for _, k, n, _ in ks).most_common(25):
        print(f"  {c:>5}  {k:<14} {name[:100]}")


if __name__ == "__main__":
    main()
