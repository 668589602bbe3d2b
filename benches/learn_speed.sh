#!/usr/bin/env bash
# Training speed in one call: the project's TD agent (sb3 configuration) against
# Stable-Baselines3's SAC with 2 and with 1 PyTorch threads, on HalfCheetah-v5, each run
# alone on the CPU cores CORES (taskset), REPS repeats alternating the sides, through
# `successrl bench learn` (whose table gives the learning-phase steps/s: updates,
# simulator, replay and evaluation between the evaluation at STARTS and the last).
# The evaluation load per training step is the benchmark's (2 episodes every 1000 steps,
# as 10 every 5000).
#
#   benches/learn_speed.sh BINARY SB3_PYTHON OUT [REPS=2] [CORES=0,1]
set -euo pipefail
bin=$1; py=$2; out=$3; reps=${4:-2}; cores=${5:-0,1}
steps=${STEPS:-7000}; starts=${STARTS:-5000}
mkdir -p "$out"
for r in $(seq 1 "$reps"); do
  for t in 2 1; do
    taskset -c "$cores" "$bin" bench learn --tasks halfcheetah --steps "$steps" --seeds 1 \
      --eval-every 1000 --eval-episodes 2 --learning-starts "$starts" --with sb3 \
      --sb3-threads "$t" --python "$py" --runs "$out/r$r-t$t/runs" --out "$out/r$r-t$t" \
      | grep -E '^\| halfcheetah' | sed "s/^/repeat $r, SB3 threads $t: /"
  done
done
