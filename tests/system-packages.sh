#!/usr/bin/env bash
# The Debian packages `make test` needs beyond the Rust toolchain, gcc and Python:
# Slurm and munge for the single-node cluster of tests/slurm.rs, and EGL with Mesa's
# software renderer for the evaluation-video tests (MuJoCo renders offscreen without a
# GPU). What is missing is installed through apt-get when this runs as root or with
# passwordless sudo (one line says what); otherwise the script exits 2 with one line
# naming what to install, before anything is built.
set -uo pipefail
PATH="$PATH:/usr/sbin:/sbin"
have() { command -v "$1" >/dev/null 2>&1; }
missing=()
# Each package with what shows it is there (the commands tests/slurm/cluster.sh runs).
have slurmctld || missing+=(slurmctld)
have slurmd || missing+=(slurmd)
for b in sinfo scontrol sbatch squeue scancel; do have "$b" || { missing+=(slurm-client); break; }; done
for b in munged mungekey munge unmunge; do have "$b" || { missing+=(munge); break; }; done
ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' || missing+=(libegl1)
ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0' || missing+=(libegl-mesa0)
ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 || missing+=(libgl1-mesa-dri)
[ ${#missing[@]} -eq 0 ] && exit 0

sudo=""
if [ "$(id -u)" != 0 ]; then
  if have sudo && sudo -n true 2>/dev/null; then
    sudo="sudo -n"
  else
    echo "error: make test needs the Debian packages ${missing[*]}: apt-get install ${missing[*]} (as root), then run make test again" >&2
    exit 2
  fi
fi
if ! have apt-get; then
  echo "error: make test needs ${missing[*]} (Debian package names) and this machine has no apt-get: install them, then run make test again" >&2
  exit 2
fi
why=()
[[ " ${missing[*]} " =~ (slurm|munge) ]] && why+=("the Slurm test's cluster")
[[ " ${missing[*]} " =~ (egl|mesa) ]] && why+=("the video tests' offscreen rendering")
echo "make test: installing ${missing[*]} with apt-get (for $(IFS=,; echo "${why[*]}" | sed 's/,/ and /'))"
# The packages' services must not start here (the Slurm test runs its own daemons).
made_policy=""
if [ ! -e /usr/sbin/policy-rc.d ]; then
  printf '#!/bin/sh\nexit 101\n' | $sudo tee /usr/sbin/policy-rc.d >/dev/null && $sudo chmod +x /usr/sbin/policy-rc.d && made_policy=1
fi
log=$(mktemp)
ok=1
{ $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}"; } >"$log" 2>&1 || ok=""
[ -z "$made_policy" ] || $sudo rm -f /usr/sbin/policy-rc.d
if [ -z "$ok" ]; then
  echo "error: apt-get install ${missing[*]} failed: $(grep -m1 -E '^(E|Err):' "$log" || tail -n 1 "$log") (full log: $log)" >&2
  exit 2
fi
rm -f "$log"
