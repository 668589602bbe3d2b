#!/usr/bin/env bash
# Training speed in one call: the project's TD agent (sb3 configuration) against
# Stable-Baselines3's SAC with each PyTorch thread count of SB3_THREADS, on each task of
# TASKS, each run alone on the CPU cores CORES (taskset), REPS repeats alternating the
# sides, through `successrl bench learn` (whose table gives the learning-phase steps/s:
# updates, simulator, replay and evaluation between the evaluation at STARTS and the last).
# The evaluation load per training step is the benchmark's (2 episodes every 1000 steps,
# as 10 every 5000).
#
#   [TASKS="halfcheetah hopper"] [SB3_THREADS="2 1"] [STEPS=7000] [STARTS=5000] \
#   benches/learn_speed.sh BINARY SB3_PYTHON OUT [REPS=2] [CORES=0,1]
#
# Each line it prints is one `bench learn` table row (ours, then SB3's) prefixed with the
# repeat, the task and SB3's thread count.
set -euo pipefail
bin=$1; py=$2; out=$3; reps=${4:-2}; cores=${5:-0,1}
steps=${STEPS:-7000}; starts=${STARTS:-5000}
tasks=${TASKS:-halfcheetah}; threads=${SB3_THREADS:-2 1}
mkdir -p "$out"
for r in $(seq 1 "$reps"); do
  for task in $tasks; do
    for t in $threads; do
      taskset -c "$cores" "$bin" bench learn --tasks "$task" --steps "$steps" --seeds 1 \
        --eval-every 1000 --eval-episodes 2 --learning-starts "$starts" --with sb3 \
        --sb3-threads "$t" --python "$py" --runs "$out/r$r-$task-t$t/runs" \
        --out "$out/r$r-$task-t$t" \
        | grep -E "^\| $task" | sed "s/^/repeat $r, $task, SB3 threads $t: /"
    done
  done
done
