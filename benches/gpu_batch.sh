#!/usr/bin/env bash
# Several benches/gpu_update.sh steps in one device call (device time is scarce and each
# call pays a machine start). The xz-compressed, stripped binaries are carried in .gpu/
# (successrl-cuda, and optionally successrl-cuda-fa for FA_BIN and successrl-tch for
# TCH_BIN; see BENCHMARKS.md for the builds). Usage, on the device machine:
#   benches/gpu_batch.sh [STEP ...]      STEP = "PRESETS|RULES|VARIANTS[|TAG]"
# with no STEP, one per line of $STEPS (default .gpu/steps.txt). A TAG runs the build successrl-cuda-TAG
# (another commit, for a before/after in one call) and keeps its outputs in TAG/; it
# replaces only the plain CUDA build (burn-*, matmul-* variants), not FA_BIN or TCH_BIN. Prints a
# condensed log (the call's visible output is limited) and keeps every output file in
# $OUT/all.tar.xz, re-packed after each step so that a call cut off by its time limit still
# returns the finished steps. cubecl's store of compiled kernels and autotune results comes
# back as $OUT/cubecl-cache.tar.xz (after the last step); carried as .gpu/cubecl-cache.tar.xz with WARM_CACHE=1, a
# fresh machine starts from it (pre-warmed), otherwise it starts cold.
set -u
t0=$(date +%s)
mkdir -p /tmp/b /tmp/o
for f in .gpu/*.xz; do
  n=$(basename "$f" .xz)
  [ -x "/tmp/b/$n" ] || { xz -dc "$f" >"/tmp/b/$n" && chmod +x "/tmp/b/$n"; }
done
# A cache carried from an earlier call: the cold start it saves is part of the result.
[ -f .gpu/cubecl-cache.tar.xz ] && [ "${WARM_CACHE:-0}" = 1 ] && tar -xJf .gpu/cubecl-cache.tar.xz
export FA_BIN=/tmp/b/successrl-cuda-fa TCH_BIN=/tmp/b/successrl-tch
# CubeCL refuses a kernel it cannot compile only at its first launch on the GPU, and then
# every run of the binary fails: the fused LayerNorm and dense checks launch those kernels
# in seconds, before the batch spends its time.
for check in "layer-norm --preset d4rl" "dense --preset d4rl"; do
  /tmp/b/successrl-cuda bench $check --backend cuda >/tmp/o/preflight.txt 2>&1 ||
    { echo "#### preflight bench $check failed:"; tail -6 /tmp/o/preflight.txt | cut -c1-300; }
done
[ $# -gt 0 ] || { mapfile -t steps <"${STEPS:-.gpu/steps.txt}"; set -- "${steps[@]}"; }
for step in "$@"; do
  IFS='|' read -r presets rules variants tag <<<"$step"
  echo "#### $presets / $rules / $variants ${tag:+/ $tag }(t=$(($(date +%s) - t0)) s)"
  VARIANTS="$variants" bash "$(dirname "$0")/gpu_update.sh" "/tmp/b/successrl-cuda${tag:+-$tag}" \
    "/tmp/o${tag:+/$tag}" "$presets" "$rules" 2>&1 |
    tee -a /tmp/o/log.txt |
    grep -a -E "^==|^successrl |^population |^eager |^capture|^optimiser |^dense |^clip |^sampling |^model|^pytorch kernels| kernels +[0-9.]+ us$|^ +[0-9]+ x +[0-9.]+ us|updates_per_s|warning|rror|^\[|Fastest|NVIDIA|TFLOP/s|^matmul " | cut -c1-330
  tar -C /tmp -cJf "$OUT/all.tar.xz" o
done
# cubecl's on-disk store (compiled kernels, autotune results) under target/, kept so a
# later call can start pre-warmed (carry it back as .gpu/cubecl-cache.tar.xz).
[ -d target ] && du -sh target && tar -cf - target | xz -1 -T0 >"$OUT/cubecl-cache.tar.xz"
echo "#### done at t=$(($(date +%s) - t0)) s"
