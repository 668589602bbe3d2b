#!/usr/bin/env bash
# The GPU update bench: gradient updates/s and peak GPU memory at the paper's three update
# configurations (bench presets d4rl, exorl, mt80) for Ps+ and C51 with 204 bins, the CUDA
# build and PyTorch doing the same update on the same GPU in the same call.
# Usage: benches/gpu_update.sh BINARY OUTDIR [PRESETS] [RULES]. $VARIANTS picks what runs
# (default: all, in this order):
#   burn-f32, burn-bf16            successrl, updates issued one by one (f32 / bf16 matmuls)
#   burn-f32-graph, burn-bf16-graph  successrl with agent.capture_update (one CUDA graph per
#                                  update), checked against the eager update (max |Δθ|)
#   fa-f32, fa-f32-graph, fa-bf16-graph  the same from $FA_BIN, the build with burn-cuda's
#                                  autotune and fusion (--features cuda,autotune,fusion)
#   fa-bf16-graph-full             that with CUBECL_AUTOTUNE_LEVEL=full (no autotune cache)
#   fa-bf16-tunelog                which kernels the autotune picked for the matmuls
#                                  (CUBECL_DEBUG_LOG; the "Fastest result" lines, cut)
#   tch-f32, tch-bf16              successrl on burn's LibTorch backend (--backend tch-cuda;
#                                  binary $TCH_BIN, linked against the machine's PyTorch; f32
#                                  matmuls in TF32 through TORCH_ALLOW_TF32_CUBLAS_OVERRIDE)
#   matmul-f32, matmul-bf16        `successrl bench matmul`: a dense layer's three products
#                                  alone vs PyTorch's (TF32 for f32); fa-matmul-f32|bf16
#                                  from $FA_BIN, tch-matmul-f32|bf16 on LibTorch; a suffix
#                                  -mE batches E independent layers (matmul-f32-m4)
#   burn-f32-graph-ln, burn-bf16-graph-ln  the graph variants with the fused LayerNorm
#                                  kernels (SUCCESSRL_LAYER_NORM=fused, the default of cuda
#                                  builds since 2026-12-24); -composed instead of -ln: the
#                                  composed LayerNorm (the default of earlier builds)
#   burn-f32-graph-burnopt, burn-bf16-graph-burnopt  the graph variants with burn's composed
#                                  optimiser step (SUCCESSRL_OPTIMISER=composed) instead of
#                                  the multi-tensor kernels (the default of cuda builds since
#                                  2026-12-25)
#   ln-check                       `successrl bench layer-norm`: one LayerNorm's forward and
#                                  backward pass, fused against composed (differences, time)
#   burn-f32-graph-sP, burn-bf16-graph-sP  population mode: P seeds in one agent
#                                  (`bench update --seeds P`; prints seed-updates/s)
#   eager, eager-graph             PyTorch eager TF32; and the whole update as one CUDA graph
#   compile, compile-bf16          torch.compile TF32 / bf16 autocast (fused Adam)
#   compile-ro                     torch.compile mode reduce-overhead (CUDA graphs inside)
#   pt-MODE[-graph][-bf16][-loop][-dev]  PyTorch in any combination: MODE eager, compile
#                                  (default mode), mang (max-autotune-no-cudagraphs), max
#                                  (max-autotune) or ro (reduce-overhead); -graph records
#                                  the whole update as one CUDA graph; -bf16 autocast;
#                                  -loop the critics as separate networks (default: one
#                                  batched network); -dev batches and noise drawn on the
#                                  device (default: drawn on the host and uploaded, as
#                                  successrl does); -prof also records 10 updates with
#                                  torch.profiler and tables its kernels by kind
#                                  (benches/gpu_count.py --torch)
# Every PyTorch variant does the preset's work: n-step targets and gradient clipping as
# configs/deep/PRESET.toml, fused Adam. Timing: $WARMUP warm-up updates (default 5; the
# first alone is the cold start), then $REPEATS runs (default 3) of $UPDATES updates
# (default 100), the median; successrl's burn-* variants the same (bench update --repeats).
# Peak memory is sampled with nvidia-smi (memory.used of the whole GPU, so it includes the
# CUDA context); each measurement has a time limit (rc 124; torch.compile: $COMPILE_LIMIT
# s, default 240).
set -u
bin=$1 out=$2 presets=${3:-"d4rl exorl mt80"} rules=${4:-"psplus c51"}
variants=${VARIANTS:-"burn-f32 burn-bf16 burn-f32-graph burn-bf16-graph fa-f32 fa-f32-graph fa-bf16-graph eager eager-graph compile compile-bf16 compile-ro"}
. "$(dirname "$0")/gpu_common.sh"
# preset → critic width depth, actor width depth, batch, critics, n-step, gradient clip
# (as configs/deep/*.toml; 0: no clip)
shape() {
  case $1 in
    d4rl) echo "512 32 512 4 256 2 1 0" ;;
    exorl) echo "1024 8 1024 8 1024 1 4 100" ;;
    mt80) echo "2048 16 2048 16 4096 1 4 100" ;;
  esac
}
warmup=${WARMUP:-5} updates=${UPDATES:-100} repeats=${REPEATS:-3}
for preset in $presets; do
  set -- $(shape "$preset")
  for rule in $rules; do
    bins=204
    torch=(python3 benches/update_torch.py --device cuda --tf32 --rule "$rule" --bins $bins
      --width "$1" --depth "$2" --actor-width "$3" --actor-depth "$4" --batch "$5" --critics "$6"
      --n-step "$7")
    [ "$8" = 0 ] || torch+=(--grad-clip "$8")
    pt=("${torch[@]}" --warmup "$warmup" --updates "$updates" --repeats "$repeats")
    bench=(bench update --rule "$rule" --bins $bins --preset "$preset" --warmup "$warmup")
    burn=("$bin" "${bench[@]}" --backend cuda --updates "$updates" --repeats "$repeats")
    fa=("${FA_BIN:-$bin}" "${bench[@]}" --backend cuda --updates "$updates" --repeats "$repeats")
    # The graph-vs-eager check runs on fresh sessions of $CHECK_UPDATES updates (default
    # 20): the eager path at D4RL and MT80 is too slow to repeat the timed run twice.
    check=(--capture --check-updates "${CHECK_UPDATES:-20}")
    limit=${COMPILE_LIMIT:-240}
    for v in $variants; do
      name="$v-$preset-$rule"
      if [[ $v =~ ^(burn-(f32|bf16)-graph)-s([0-9]+)$ ]]; then
        peak "$name" 300 "${burn[@]}" --precision "${BASH_REMATCH[2]}" "${check[@]}" --seeds "${BASH_REMATCH[3]}"
        continue
      fi
      if [[ $v =~ ^pt-(eager|compile|mang|max|ro)((-graph|-bf16|-loop|-dev|-prof)*)$ ]]; then
        flags=()
        case ${BASH_REMATCH[1]} in
          compile) flags+=(--compile) ;;
          mang) flags+=(--compile --compile-mode max-autotune-no-cudagraphs) ;;
          max) flags+=(--compile --compile-mode max-autotune) ;;
          ro) flags+=(--compile --compile-mode reduce-overhead) ;;
        esac
        opts=${BASH_REMATCH[2]}
        [[ $opts == *-graph* ]] && flags+=(--cuda-graph)
        [[ $opts == *-bf16* ]] && flags+=(--bf16)
        [[ $opts == *-loop* ]] && flags+=(--ensemble loop)
        if [[ $opts == *-dev* ]]; then flags+=(--data device); else flags+=(--data host); fi
        [[ $opts == *-prof* ]] && flags+=(--profile 10 --profile-out "$out/$name.kernels.json")
        peak "$name" "$limit" "${pt[@]}" "${flags[@]}"
        [[ $opts == *-prof* ]] && python3 "$(dirname "$0")/gpu_count.py" --torch "$out/$name.kernels.json"
        continue
      fi
      case $v in
        burn-f32) peak "$name" 150 "${burn[@]}" --precision f32 ;;
        burn-bf16) peak "$name" 150 "${burn[@]}" --precision bf16 ;;
        burn-f32-graph) peak "$name" 200 "${burn[@]}" --precision f32 "${check[@]}" ;;
        burn-bf16-graph) peak "$name" 200 "${burn[@]}" --precision bf16 "${check[@]}" ;;
        burn-f32-graph-ln | burn-bf16-graph-ln)
          p=${v#burn-}; SUCCESSRL_LAYER_NORM=fused peak "$name" 200 "${burn[@]}" --precision "${p%%-*}" "${check[@]}" ;;
        burn-f32-graph-burnopt | burn-bf16-graph-burnopt)
          p=${v#burn-}; SUCCESSRL_OPTIMISER=composed peak "$name" 200 "${burn[@]}" --precision "${p%%-*}" "${check[@]}" ;;
        burn-f32-graph-composed | burn-bf16-graph-composed)
          p=${v#burn-}; SUCCESSRL_LAYER_NORM=composed peak "$name" 200 "${burn[@]}" --precision "${p%%-*}" "${check[@]}" ;;
        ln-check) timed "$name" 120 "$bin" bench layer-norm --preset "$preset" --backend cuda ;;
        fa-f32) peak "$name" 300 "${fa[@]}" --precision f32 ;;
        fa-f32-graph) peak "$name" 300 "${fa[@]}" --precision f32 "${check[@]}" ;;
        fa-bf16-graph) peak "$name" 300 "${fa[@]}" --precision bf16 "${check[@]}" ;;
        fa-bf16-graph-full) CUBECL_AUTOTUNE_LEVEL=full CUBECL_AUTOTUNE_CACHE=false \
          peak "$name" 400 "${fa[@]}" --precision bf16 "${check[@]}" ;;
        fa-bf16-tunelog)
          CUBECL_DEBUG_LOG="$out/$name.log" CUBECL_AUTOTUNE_CACHE=false \
            timed "$name" 300 "${fa[@]:0:${#fa[@]}-2}" --updates 2 --precision bf16
          grep -a "Fastest result" "$out/$name.log" | grep -ai matmul | cut -c1-240 | sort | uniq -c | head -40
          rm -f "$out/$name.log" ;;
        tch-f32 | tch-bf16)
          torch_lib=$(python3 -c "import os, torch; print(os.path.dirname(torch.__file__) + '/lib')")
          LD_LIBRARY_PATH="$torch_lib:$LD_LIBRARY_PATH" TORCH_ALLOW_TF32_CUBLAS_OVERRIDE=1 \
            peak "$name" 150 "${TCH_BIN:?set TCH_BIN to the tch build}" "${bench[@]}" --updates 10 \
            --backend tch-cuda --precision "${v#tch-}" ;;
        matmul-* | fa-matmul-* | tch-matmul-*)
          members=1
          [[ $v =~ -m([0-9]+)$ ]] && members=${BASH_REMATCH[1]}
          mm=(bench matmul --preset "$preset" --precision "$([[ $v == *bf16* ]] && echo bf16 || echo f32)"
            --members "$members" --python python3 --torch-device cuda --tf32)
          case $v in
            fa-*) timed "$name" 200 "${FA_BIN:-$bin}" "${mm[@]}" --backend cuda ;;
            tch-*)
              torch_lib=$(python3 -c "import os, torch; print(os.path.dirname(torch.__file__) + '/lib')")
              LD_LIBRARY_PATH="$torch_lib:$LD_LIBRARY_PATH" TORCH_ALLOW_TF32_CUBLAS_OVERRIDE=1 \
                timed "$name" 120 "${TCH_BIN:?set TCH_BIN to the tch build}" "${mm[@]}" --backend tch-cuda ;;
            *) timed "$name" 120 "$bin" "${mm[@]}" --backend cuda ;;
          esac ;;
        eager) peak "$name" 90 "${torch[@]}" --warmup 3 --updates 20 ;;
        eager-graph) peak "$name" 90 "${torch[@]}" --cuda-graph --warmup 3 --updates 20 ;;
        compile) peak "$name" "$limit" "${torch[@]}" --compile --warmup 3 --updates 20 ;;
        compile-bf16) peak "$name" "$limit" "${torch[@]}" --compile --bf16 --warmup 3 --updates 20 ;;
        compile-ro) peak "$name" "$limit" "${torch[@]}" --compile --compile-mode reduce-overhead --warmup 3 --updates 20 ;;
        *) echo "unknown variant $v" >&2; exit 2 ;;
      esac
    done
  done
done
