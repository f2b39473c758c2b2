#!/usr/bin/env bash
# How fast replicates of one checkpoint part (docs/model.md, "Replicates of a
# branch"): branches with branch_seed 1 and 2 are run to several times after
# the branch point, and the rms difference of their particle velocities is
# printed against the particles' velocity fluctuation (sqrt 2 of it: the two
# are independent).
#
#   scripts/bench/replicate-decorrelation.sh SCENE.toml CHECKPOINT [--worker PATH] [--threads N]
#
# SCENE.toml is the scene whose final checkpoint CHECKPOINT is: its t_end is
# taken as the branch point and replaced; the checkpoint may come from any
# build (--restart-any-build). Prints one JSON line per time after the kick.
set -euo pipefail
usage() { sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; }
[[ ${1:-} == -h || ${1:-} == --help ]] && { usage; exit 0; }
[[ $# -ge 2 ]] || { usage >&2; exit 2; }
scene=$(realpath "$1") ckpt=$(realpath "$2"); shift 2
here=$(cd "$(dirname "$0")" && pwd)
worker=${WETBED_WORKER:-$here/../../build/bin/wetbed-worker} threads=2
while [[ $# -gt 0 ]]; do
  case "$1" in
    --worker) worker=$(realpath "$2"); shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "replicate-decorrelation: unknown option $1" >&2; exit 2 ;;
  esac
done
PY=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
t0=$(sed -n 's/^t_end *= *//p' "$scene")
[[ -n $t0 ]] || { echo "replicate-decorrelation: $scene has no t_end" >&2; exit 2; }
for after in 0.001 0.005 0.01 0.02 0.04; do
  t_end=$("$PY" -c "print(round($t0 + $after, 9))")
  for s in 1 2; do
    { grep -v '^t_end' "$scene"; echo "t_end = $t_end"; echo "branch_seed = $s"; } > "$work/b$s.toml"
    "$worker" run "$work/b$s.toml" --restart "$ckpt" --restart-any-build --out "$work/b$s.h5" --threads "$threads" --quiet \
      > "$work/b$s.log" 2>&1 || { echo "replicate-decorrelation: run failed:" >&2; tail -n 5 "$work/b$s.log" >&2; exit 1; }
  done
  "$PY" - "$work/b1.h5" "$work/b2.h5" "$after" <<'PY'
import sys, h5py, numpy as np
v = [np.asarray(h5py.File(p, "r")["final/velocity"]) for p in sys.argv[1:3]]
fluct = np.sqrt(np.mean((v[0] - v[0].mean(0)) ** 2))
dv = np.sqrt(np.mean((v[0] - v[1]) ** 2))
print('{"after_s": %s, "rms_velocity_difference": %.4g, "velocity_fluctuation": %.4g, "ratio": %.4g}' % (sys.argv[3], dv, fluct, dv / fluct))
PY
done
