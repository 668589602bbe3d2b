# Shared by the GPU scripts (sourced): the CUDA toolkit for NVRTC, the GPU's name in
# $out/gpu.txt, and `timed NAME LIMIT CMD...`, which runs CMD under a time limit (rc 124
# when hit), keeps its stdout+stderr in $out/NAME.txt and prints it (the ends of a long
# one) with the wall time.
# `peak NAME LIMIT CMD...` does the same and samples the GPU memory. Expects $out to be set.
export CUDA_PATH=${CUDA_PATH:-/usr/local/cuda-13.0}
export LD_LIBRARY_PATH=$CUDA_PATH/lib64:${LD_LIBRARY_PATH:-}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$out/gpu.txt"
timed() {
  local name=$1 limit=$2 t0 rc; shift 2
  t0=$(date +%s.%N)
  timeout "$limit" "$@" >"$out/$name.txt" 2>&1; rc=$?
  echo "== $name: rc $rc, $(awk "BEGIN{printf \"%.1f\", $(date +%s.%N) - $t0}") s"
  # Long output (a traceback) is cut to its ends: the call's visible output is limited.
  if [ "$(wc -l <"$out/$name.txt")" -gt 24 ]; then
    head -4 "$out/$name.txt"; echo "[...]"; tail -16 "$out/$name.txt" | cut -c1-400
  else
    cat "$out/$name.txt"
  fi
}
# `peak NAME LIMIT CMD...`: `timed`, sampling the GPU's memory.used every 100 ms; the
# maximum (MiB) goes to $out/NAME.mem and is printed.
peak() {
  local name=$1 sampler
  nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 100 >"$out/$name.samples" &
  sampler=$!
  timed "$@"
  kill "$sampler" 2>/dev/null; wait "$sampler" 2>/dev/null
  sort -n "$out/$name.samples" | tail -1 >"$out/$name.mem"
  rm -f "$out/$name.samples"
  echo "== $name: peak GPU memory.used $(cat "$out/$name.mem") MiB"
}
