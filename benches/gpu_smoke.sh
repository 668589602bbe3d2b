#!/usr/bin/env bash
# One deep update and a short training run on the GPU with a CUDA build of successrl.
# Usage: benches/gpu_smoke.sh BINARY OUTDIR. Needs the CUDA toolkit (NVRTC headers) at
# $CUDA_PATH (default /usr/local/cuda-13.0). Cold start is counted: the first process
# compiles and autotunes every kernel (cubecl caches them on disk for later processes).
set -u
bin=$1 out=$2
. "$(dirname "$0")/gpu_common.sh"
for pass in cold:200 warm:100; do
  timed "update-${pass%:*}" "${pass#*:}" "$bin" bench update --backend cuda --rule psplus --preset pendulum \
    --warmup 1 --updates 20
done
timed update-256x3 150 "$bin" bench update --backend cuda --rule psplus --preset d4rl \
  --width 256 --depth 3 --warmup 2 --updates 20
cfg=$(mktemp --suffix .toml)
printf '[train]\nrandom_steps = 100\neval_every = 100\neval_episodes = 1\ncheckpoint_every = 100\n' >"$cfg"
run=$(mktemp -d)
timed train 120 "$bin" train --backend cuda --rule td --steps 300 --config "$cfg" --out "$run"
cp "$run/metrics.csv" "$out/train-metrics.csv" && cat "$out/train-metrics.csv"
