#!/usr/bin/env bash
# Kernels per update and their GPU time by phase and kind (benches/gpu_count.py), from
# Nsight Compute's per-kernel profile of eager updates with the phase marks on
# (SUCCESSRL_PHASE_MARKS=1). A captured update replays the same launches from its graph,
# so the kernel count is the graph's kernel-node count.
# Usage, on the device machine: benches/gpu_count.sh BINARY OUTDIR "PRESET RULE PRECISION" ...
# e.g. benches/gpu_count.sh /tmp/b/successrl-cuda /tmp/o/count "d4rl psplus f32" "mt80 psplus bf16"
# Each profile is kept as OUTDIR/ncu-PRESET-RULE-PRECISION.csv and its table printed.
set -u
bin=$1 out=$2; shift 2
. "$(dirname "$0")/gpu_common.sh"
ncu=$(command -v ncu || ls /usr/local/cuda*/bin/ncu 2>/dev/null | head -1)
[ -n "$ncu" ] || { echo "gpu_count.sh: no ncu (Nsight Compute) on PATH or in /usr/local/cuda*/bin" >&2; exit 2; }
for step in "$@"; do
  read -r preset rule precision <<<"$step"
  name=ncu-$preset-$rule-$precision
  # One warm-up update (kernel compilation) and two timed ones: the table counts the last
  # complete update, from one critic-loss mark to the next.
  SUCCESSRL_PHASE_MARKS=1 timed "$name" "${COUNT_LIMIT:-400}" "$ncu" --csv --page raw \
    --metrics gpu__time_duration.sum --print-kernel-base function --cache-control none \
    --clock-control none --log-file "$out/$name.csv" \
    "$bin" bench update --backend cuda --preset "$preset" --rule "$rule" \
    --precision "$precision" --warmup 1 --updates 2
  python3 "$(dirname "$0")/gpu_count.py" "$out/$name.csv" --markdown | tee "$out/$name.md"
done
