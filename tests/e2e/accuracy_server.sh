#!/usr/bin/env bash
# wetbed-bench accuracy --server end to end (issue 24, docs/speed-vs-error.md
# "As a sweep"): the --quick ladder submitted to a real server and run by a
# worker must give the same report numbers as the same ladder run locally
# (one thread each, deterministic runs, the same branch_seeds), and leave the
# sweep files it submitted beside the report. Usage: accuracy_server.sh BIN_DIR
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e-accuracy
start_server
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --work-dir "$WORK/wd" \
  > "$WORK/worker.log" 2>&1 &
PIDS+=("$!")

"$BIN/wetbed-bench" accuracy --quick --threads 1 --server "$ADDR" --token-file "$DATA/client.token" \
  --out "$WORK/service" > "$WORK/service.log" 2>&1 || fail "accuracy --server: $(tail -20 "$WORK/service.log")"
"$BIN/wetbed-bench" accuracy --quick --threads 1 --out "$WORK/local" > "$WORK/local.log" 2>&1 ||
  fail "accuracy (local): $(tail -20 "$WORK/local.log")"

for f in spin-up-dry spin-up-wet ladder-dry ladder-wet; do
  [ -s "$WORK/service/speed-vs-error-$f.toml" ] || fail "no sweep file speed-vs-error-$f.toml: $(ls "$WORK/service")"
done
grep -q '^start_from = "sweeps/1/jobs/0"' "$WORK/service/speed-vs-error-ladder-dry.toml" ||
  fail "the dry ladder does not branch from the dry spin-up: $(head -5 "$WORK/service/speed-vs-error-ladder-dry.toml")"
grep -q '^replicates = 2' "$WORK/service/speed-vs-error-ladder-wet.toml" || fail "the wet ladder has no replicates"
grep -q "The runs were jobs of the service at $ADDR" "$WORK/service/speed-vs-error.md" || fail "the report does not say so"
[ ! -e "$WORK/service/.speed-vs-error-downloads" ] || fail "the downloads were left behind"

/usr/bin/python3 - "$WORK/local/speed-vs-error.csv" "$WORK/service/speed-vs-error.csv" <<'PY' || fail "the reports differ"
import csv, sys
local = list(csv.DictReader(open(sys.argv[1])))
service = list(csv.DictReader(open(sys.argv[2])))
assert len(local) == len(service) == 29, (len(local), len(service))
physics = ["scene", "axis", "setting", "Nx", "dt_p_over_tc", "substeps", "drag_correction", "c_wet", "replicates",
           "t_simulated_s", "particles", "slip_over_vt_mean", "slip_over_vt_sem", "slip_over_vt_std", "Z_mean",
           "error", "error_sigma", "within_ref_sem", "one_run", "reached"]
for a, b in zip(local, service):
    for k in physics:
        assert a[k] == b[k], (a["scene"], a["setting"], k, a[k], b[k])
print("29 rows equal in", len(physics), "columns")
PY
echo "accuracy_server: ok"
