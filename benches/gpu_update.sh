#!/usr/bin/env bash
# Issue 8's bench: gradient updates/s and peak GPU memory at the paper's three update
# configurations (bench presets d4rl, exorl, mt80) for Ps+ and C51 with 204 bins: the
# CUDA build (f32 and bf16 matrix products), PyTorch eager (TF32) and torch.compile
# (TF32, then bf16 autocast; fused Adam) doing the same update on the same GPU in the
# same call.
# Usage: benches/gpu_update.sh BINARY OUTDIR [PRESETS] [RULES]. Peak memory is sampled
# with nvidia-smi (memory.used of the whole GPU, so it includes the CUDA context);
# each measurement has a time limit (rc 124; torch.compile: $COMPILE_LIMIT s, default 240).
set -u
bin=$1 out=$2 presets=${3:-"d4rl exorl mt80"} rules=${4:-"psplus c51"}
. "$(dirname "$0")/gpu_common.sh"
# preset → critic width depth, actor width depth, batch, critics (as configs/deep/*.toml)
shape() {
  case $1 in
    d4rl) echo "512 32 512 4 256 2" ;;
    exorl) echo "1024 8 1024 8 1024 1" ;;
    mt80) echo "2048 16 2048 16 4096 1" ;;
  esac
}
for preset in $presets; do
  set -- $(shape "$preset")
  for rule in $rules; do
    bins=204
    torch=(python3 benches/update_torch.py --device cuda --tf32 --rule "$rule" --bins $bins
      --width "$1" --depth "$2" --actor-width "$3" --actor-depth "$4" --batch "$5" --critics "$6")
    for precision in f32 bf16; do
      peak "burn-$preset-$rule-$precision" 150 "$bin" bench update --backend cuda --rule "$rule" \
        --bins $bins --preset "$preset" --precision $precision --warmup 2 --updates 10
    done
    peak "eager-$preset-$rule" 90 "${torch[@]}" --warmup 3 --updates 20
    peak "compile-$preset-$rule" "${COMPILE_LIMIT:-240}" "${torch[@]}" --compile --warmup 3 --updates 20
    peak "compile-bf16-$preset-$rule" "${COMPILE_LIMIT:-240}" "${torch[@]}" --compile --bf16 --warmup 3 --updates 20
  done
done
