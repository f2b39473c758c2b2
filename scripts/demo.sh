#!/usr/bin/env bash
# The main job: sets everything up, starts a wetbed-server with its SQLite
# store in demo-output/service, starts a worker, submits the bundled demo
# sweep (examples/demo-sweep.toml), watches it, prints the results table and
# writes the slip-versus-Bond plot. On two cores, once built: 40 s in all, the
# three jobs 4, 11 and 11 s (measured 2026-12-22). From a fresh clone
# scripts/setup.sh first builds the project, about 8 minutes more.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
BIN=build/bin
OUT=demo-output
DATA=$OUT/service
mkdir -p "$DATA"
PORT=${WETBED_DEMO_PORT:-50551}
export WETBED_SERVER=127.0.0.1:$PORT
PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

"$BIN/wetbed-server" --data-dir "$DATA" --listen "$WETBED_SERVER" > "$OUT/server.log" 2>&1 &
PIDS+=($!)
for _ in $(seq 1 100); do grep -q listening "$OUT/server.log" && break; sleep 0.1; done
grep -q listening "$OUT/server.log" || { cat "$OUT/server.log"; exit 1; }
export WETBED_TOKEN=$(cat "$DATA/client.token")

"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --idle-exit 30 > "$OUT/worker.log" 2>&1 &
PIDS+=($!)

SWEEP=$("$BIN/wetbed" submit examples/demo-sweep.toml | awk '{print $1}')
echo "submitted $SWEEP (examples/demo-sweep.toml)"
"$BIN/wetbed" watch "$SWEEP"
echo
"$BIN/wetbed" results "$SWEEP"
"$BIN/wetbed" results "$SWEEP" --format csv > "$OUT/demo-results.csv"
"$BIN/wetbed" plot "$SWEEP" --x Bo --y slip_over_vt_mean -o "$OUT/slip-vs-Bo.png"
"$BIN/wetbed" download "$SWEEP" -o "$OUT/results" --overwrite > /dev/null  # the demo's own folder
echo "results: $OUT/demo-results.csv, plot: $OUT/slip-vs-Bo.png, result files: $OUT/results/"
