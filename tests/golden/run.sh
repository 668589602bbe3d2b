#!/usr/bin/env bash
# Golden outputs of the training loop: short runs of every rule on every path the loop has
# (native Pendulum online, an online multitask pendulum set, offline MT80 on the TD-MPC2
# test chunk, RLPD and offline→online on a bridge task), digested file by file. What a
# refactor must leave unchanged: each run's metrics (without the wall-clock column),
# per-task tables, calibration and gradient tables, run.json, config.toml and the
# checkpoint's bytes, and the first line of any error.
#
#   tests/golden/run.sh BIN WORK > digests.txt
#
# BIN is a successrl binary, WORK an empty scratch directory (kept for inspection). The
# digests hold for one platform (CPU SIMD class and C library: run.json's `platform`);
# tests/golden.rs compares them with the recorded ones (`--ignored`).
set -uo pipefail
bin=$1
work=$2
here=$(cd "$(dirname "$0")" && pwd)
chunk="$here/../../deep/tests/data/tdmpc2/chunk_0.pt"
mkdir -p "$work"
rules="td hl-gauss c51 two-hot psplus psplus-log psplus-beta"
small=(--set 'agent.actor={width=16,depth=2}' --set 'agent.critic={width=16,depth=2}'
  --set agent.batch_size=32 --set agent.bins=11 --set train.eval_episodes=1
  --no-tensorboard)

# One file's digest line: metrics without the wall-clock column (CSV) or key (JSON lines).
digest() {
  local name=$1 file=$2
  case "$name" in
    metrics.csv) sed -E 's/,[^,]*$//' "$file" ;;
    metrics.jsonl) sed -E 's/,?"wall_seconds":[^,}]*//' "$file" ;;
    # The offline data's path is the scratch directory's.
    config.toml) sed "s|$work|WORK|g" "$file" ;;
    *) cat "$file" ;;
  esac | sha256sum | cut -c1-16 | sed "s|^|$name |"
}

# Trains with `train ARGS…` into WORK/NAME and prints NAME's digests.
case_run() {
  local name=$1
  shift
  local out="$work/$name"
  local err
  if ! err=$("$bin" train "$@" --out "$out" 2>&1 >/dev/null); then
    echo "$name error: $(printf '%s' "$err" | grep -m1 '^error:' | sed "s|$work|WORK|g")"
    return
  fi
  for f in metrics.csv metrics.jsonl tasks.csv task_gradients.csv calibration.csv run.json config.toml; do
    [ -f "$out/$f" ] && digest "$f" "$out/$f" | sed "s|^|$name |"
  done
  for f in $(cd "$out/checkpoint" && ls); do
    digest "checkpoint/$f" "$out/checkpoint/$f" | sed "s|^|$name |"
  done
}

# Data: the TD-MPC2 chunk imported (its out-of-range rewards clipped), and a synthetic
# set for the bridge task's RLPD run.
"$bin" data import "$chunk" --format tdmpc2 --clip-rewards --out "$work/mt80" >/dev/null 2>&1 \
  || { echo "import failed" >&2; exit 1; }
"$bin" data synth --suite mt80 --tasks pendulum-swingup,cup-catch --transitions 2000 \
  --episode 100 --out "$work/synth" >/dev/null 2>&1 || { echo "synth failed" >&2; exit 1; }

for rule in $rules; do
  # β-KL targets are 1-step (Appendix A.4); MT80's preset is 4-step.
  nstep=(); [ "$rule" = psplus-beta ] && nstep=(--set agent.n_step=1)
  case_run "pendulum-$rule" --rule "$rule" --env pendulum --seed 1 --steps 400 "${small[@]}" \
    --set train.random_steps=100 --set train.eval_every=200 --set train.checkpoint_every=200 \
    --set train.calibration_episodes=1
  case_run "multitask-$rule" --rule "$rule" --suite native --tasks pendulum-r0.01,pendulum-r100 \
    --seed 2 --steps 300 "${small[@]}" --set train.random_steps=100 --set train.eval_every=150 \
    --set train.checkpoint_every=150 --set train.calibration_episodes=1
  case_run "mt80-$rule" --rule "$rule" --preset mt80 --suite mt80 \
    --tasks walker-stand,pendulum-swingup,mw-reach,cup-catch --offline-data "$work/mt80" \
    --seed 3 --steps 60 "${small[@]}" "${nstep[@]}" --set agent.matmul_precision=f32 \
    --set train.eval_every=60 --set train.checkpoint_every=30 --set train.eval_envs=4 \
    --set train.clip_rewards=true
  case_run "rlpd-$rule" --rule "$rule" --suite mt80 --task pendulum-swingup \
    --offline-data "$work/synth" --seed 4 --steps 300 "${small[@]}" \
    --set train.protocol=rlpd --set train.offline_ratio=0.5 --set train.random_steps=50 \
    --set train.eval_every=150 --set train.checkpoint_every=150
done
case_run "offline-online-td" --rule td --suite mt80 --task pendulum-swingup \
  --offline-data "$work/synth" --seed 5 --steps 300 "${small[@]}" \
  --set train.protocol=offline-online --set train.offline_steps=100 \
  --set train.offline_ratio=0.5 --set train.random_steps=0 --set train.eval_every=100 \
  --set train.checkpoint_every=100

# Run directories of the previous layout (tests/golden/old-layout, written by the code the
# digests were recorded from, with 8-wide networks) resumed to where that code's whole
# runs ended: the resumed weights and metrics must be the whole runs'.
old="$here/old-layout"
resume_old() {
  local name=$1
  shift
  local out="$work/old-$name"
  cp -r "$old/$name" "$out"
  if ! err=$("$bin" train --resume --out "$out" "$@" 2>&1 >/dev/null); then
    echo "old-$name error: $(printf '%s' "$err" | grep -m1 '^error:' | sed "s|$work|WORK|g")"
    return
  fi
  for f in metrics.csv tasks.csv checkpoint/tensors.bin; do
    [ -f "$out/$f" ] && digest "$f" "$out/$f" | sed "s|^|old-$name |"
  done
}
resume_old single --steps 300
resume_old multitask --steps 300
resume_old mt80 --steps 60 --offline-data "$old/data"
