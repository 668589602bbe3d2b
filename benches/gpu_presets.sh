#!/usr/bin/env bash
# The GPU starting point: gradient updates/s of the CUDA build at the paper's three
# update configurations (bench presets d4rl, exorl, mt80; rule psplus), with PyTorch eager
# (fp32, then TF32) doing the same update on the same GPU in the same run.
# Usage: benches/gpu_presets.sh BINARY OUTDIR. Each measurement has a time limit (rc 124).
set -u
bin=$1 out=$2
. "$(dirname "$0")/gpu_common.sh"
# preset: critic width depth, actor width depth, batch, critics (the torch script is 1-step
# and has no task embedding; burn runs the presets as configured, n-step and all)
for spec in "d4rl 512 32 512 4 256 2" "exorl 1024 8 1024 8 1024 1" "mt80 2048 16 2048 16 4096 1"; do
  set -- $spec
  for tf32 in "" --tf32; do
    timed "torch-$1${tf32}" 90 python3 benches/update_torch.py --device cuda $tf32 --rule psplus \
      --width "$2" --depth "$3" --actor-width "$4" --actor-depth "$5" --batch "$6" --critics "$7" --warmup 3 --updates 20
  done
  timed "burn-$1" 100 "$bin" bench update --backend cuda --rule psplus --preset "$1" --warmup 1 --updates 5
done
