#!/usr/bin/env bash
# Runs a set of scenes with two wetbed-worker binaries and checks that their
# results hold the same physics bit for bit: every dataset under /final and
# /timeseries equal (wall-clock timings and the build id may differ). For
# changes that must not change results (refactors, faster kernels).
#
#   scripts/check/same-physics.sh OLD_WORKER NEW_WORKER [--from-dry CKPT --from-wet CKPT]
#
# Scenes: a binary collision (dry, wet), the homogeneous-cooling granular
# gas (dry, frictionless, wet CLBV, wet LT), and the fluidized bed in a
# 9 x 36 x 9-cell box (dry, wet CLBV, wet LT), each at 1 and 2 threads. With
# --from-dry / --from-wet (checkpoints of that fluidized box, e.g. at
# t = 0.3 s) the fluidized runs continue those developed beds for 0.01 s
# (--restart-any-build: the checkpoints may come from either binary).
# Exit 0 when every pair matches; 1 with the first difference of each.
set -euo pipefail

usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; }
[[ $# -ge 2 ]] || { usage >&2; exit 2; }
old=$(realpath "$1") new=$(realpath "$2"); shift 2
from_dry="" from_wet=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --from-dry) from_dry=$(realpath "$2"); shift 2 ;;
    --from-wet) from_wet=$(realpath "$2"); shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "same-physics: unknown option $1" >&2; exit 2 ;;
  esac
done
PY=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

scene() {  # name, then TOML lines
  local name=$1; shift
  printf '%s\n' "$@" > "$work/$name.toml"
}
scene collision-dry 'preset = "binary-collision"' 'tangential_speed = 0.05'
scene collision-wet 'preset = "binary-collision"' 'tangential_speed = 0.05' 'Bo = 10' 'Lambda = 0.01'
gas='preset = "homogeneous-cooling"
Lx = 0.004
Ly = 0.004
Lz = 0.004
phi = 0.2
t_end = 0.003
output_every = 200'
scene cooling-dry "$gas"
scene cooling-frictionless "$gas" 'friction = false'
scene cooling-clbv "$gas" 'Bo = 10' 'Lambda = 0.01'
scene cooling-lt "$gas" 'Bo = 10' 'Lambda = 0.01' 'liquid_model = "lt"'
bed='preset = "fluidized"
Nx = 9
Ny = 36
Nz = 9
cell_size = 4.4444e-4
seed = 4'
if [[ -n $from_dry ]]; then
  scene bed-dry "$bed" 't_end = 0.31'
else
  scene bed-dry "$bed" 't_end = 0.01'
fi
if [[ -n $from_wet ]]; then
  scene bed-clbv "$bed" 'Bo = 10' 'Lambda = 0.0061' 't_end = 0.31'
else
  scene bed-clbv "$bed" 'Bo = 10' 'Lambda = 0.0061' 't_end = 0.01'
fi
scene bed-lt "$bed" 'Bo = 10' 'Lambda = 0.0061' 'liquid_model = "lt"' 't_end = 0.01'

restart_of() {
  case "$1" in
    bed-dry) [[ -n $from_dry ]] && echo "--restart $from_dry --restart-any-build" ;;
    bed-clbv) [[ -n $from_wet ]] && echo "--restart $from_wet --restart-any-build" ;;
  esac
  return 0
}

failed=0
for toml in "$work"/*.toml; do
  name=$(basename "$toml" .toml)
  for threads in 1 2; do
    for which in old new; do
      bin=$old; [[ $which == new ]] && bin=$new
      # shellcheck disable=SC2046  # the restart options are meant to split
      "$bin" run "$toml" --out "$work/$name-$threads-$which.h5" --threads "$threads" --quiet \
        $(restart_of "$name")
    done
    if $PY - "$work/$name-$threads-old.h5" "$work/$name-$threads-new.h5" <<'PYEOF'; then
import sys, h5py, numpy as np
a, b = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
names = []
for g in ("final", "timeseries"):
    if g in a:
        a[g].visit(lambda n, g=g: names.append(g + "/" + n))
for n in names:
    x, y = a[n], b.get(n)
    if not isinstance(x, h5py.Dataset):
        continue
    if y is None:
        sys.exit("missing " + n)
    if np.asarray(x).tobytes() != np.asarray(y).tobytes():
        sys.exit("differs: " + n)
print("%d datasets" % len([n for n in names if isinstance(a[n], h5py.Dataset)]))
PYEOF
      echo "same-physics: $name, $threads thread(s): bitwise equal"
    else
      echo "same-physics: $name, $threads thread(s): DIFFERENT" >&2
      failed=1
    fi
  done
done
exit $failed
