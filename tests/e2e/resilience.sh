#!/usr/bin/env bash
# End-to-end cases of issue 25 "Inputs that must not hurt the server or a
# worker", with real processes on loopback. Usage: resilience.sh BIN_DIR
#   1. short leases across a server restart: with --lease-seconds 6 the
#      server is killed while a job runs and restarted 4 s later; the worker
#      keeps its lease (one attempt, no LEASE_EXPIRED, no restart from t = 0);
#   2. a worker killed after its result was written: the next
#      `wetbed-worker serve` with the same work folder delivers it if the
#      server still holds that lease, else deletes it, and says so on stderr;
#   3. a job bigger than a worker's --max-memory is never leased to it (no
#      attempt is spent) and a worker with room runs it; a job whose
#      allocation fails on the worker fails at once, for good, naming what
#      ran out.
# Waits are bounded polls for events, not timing thresholds.
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e-res
CLIENT="$BIN/wetbed"
export WETBED_SERVER=$ADDR

# start_server LEASE_SECONDS N: starts the server and waits for its N-th ready line.
start_server() {
  "$BIN/wetbed-server" --data-dir "$DATA" --listen "$ADDR" --lease-seconds "$1" >> "$WORK/server.log" 2>&1 &
  SERVER=$!
  PIDS+=("$SERVER")
  for _ in $(seq 1 200); do
    [ "$(grep -c listening "$WORK/server.log" 2>/dev/null)" -ge "$2" ] && return 0
    sleep 0.1
  done
  cat "$WORK/server.log" >&2
  fail "server did not start"
}
# wait_log FILE PATTERN SECONDS: waits until FILE has a line matching PATTERN.
wait_log() {
  for _ in $(seq 1 $(($3 * 10))); do
    grep -q "$2" "$1" 2>/dev/null && return 0
    sleep 0.1
  done
  return 1
}
# Waits up to $2 seconds for process $1 to exit; fails (status 1) otherwise.
wait_exit() { timeout "$2" bash -c "while kill -0 $1 2>/dev/null; do sleep 0.2; done"; }
# wait_state JOB STATE SECONDS
wait_state() {
  for _ in $(seq 1 $(($3 * 5))); do
    "$CLIENT" status "$1" 2>/dev/null | head -1 | grep -q "$2" && return 0
    sleep 0.2
  done
  return 1
}

start_server 6 1
export WETBED_TOKEN=$(cat "$DATA/client.token")

# A DEM-only scene of a few thousand particles: about 0.35 s of wall time per
# 0.01 s simulated on one thread here, so t_end = 0.6 runs about 20 s.
cat > "$WORK/long.toml" <<'TOML'
name = "long"
checkpoint_every = 0
[scene]
preset = "homogeneous-cooling"
Lx = 0.004
Ly = 0.004
Lz = 0.004
t_end = 0.6
[sweep]
seed = [1]
TOML

# --- 1. a 4 s server outage under 6 s leases --------------------------------
JOB=$("$CLIENT" submit "$WORK/long.toml" | awk '{print $1}')/jobs/0
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd1" \
  > "$WORK/worker1.log" 2>&1 &
W1=$!
PIDS+=("$W1")
wait_log "$WORK/worker1.log" "running $JOB" 30 || fail "the worker did not start $JOB: $(cat "$WORK/worker1.log")"
# Progress reached the server: the worker is well into the job.
for _ in $(seq 1 100); do "$CLIENT" status "$JOB" | head -1 | grep -q running && break; sleep 0.1; done
kill -TERM "$SERVER"; wait_exit "$SERVER" 20 || true
sleep 4  # the outage
start_server 6 2
wait_exit "$W1" 120 || fail "the worker did not finish $JOB after the outage: $(tail -5 "$WORK/worker1.log")"
"$CLIENT" status "$JOB" > "$WORK/job1.txt"
grep -q succeeded "$WORK/job1.txt" || fail "after the outage: $(cat "$WORK/job1.txt"; tail -5 "$WORK/worker1.log")"
[ "$(grep -c "  attempt " "$WORK/job1.txt")" = 1 ] ||
  fail "the outage cost an attempt: $(cat "$WORK/job1.txt"; cat "$WORK/worker1.log")"
grep -q "lease expired" "$WORK/job1.txt" && fail "the lease expired over the outage: $(cat "$WORK/job1.txt")"
grep -q "resumed" "$WORK/job1.txt" && fail "the job was restarted: $(cat "$WORK/job1.txt")"

# --- 2. a worker killed with its finished result not yet delivered -------------
sed -e 's/^t_end = 0.6/t_end = 0.15/' -e 's/^name = "long"/name = "short"/' "$WORK/long.toml" > "$WORK/short.toml"
# kill_before_delivery JOB WD LOG: runs JOB on a worker in WD, takes the server
# down while it runs, kills the worker (SIGKILL) while it retries the upload,
# and starts the server again.
kill_before_delivery() {
  local job=$1 wd=$2 log=$3 n=$4
  "$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$wd" \
    > "$WORK/$log" 2>&1 &
  local w=$!
  PIDS+=("$w")
  wait_log "$WORK/$log" "running $job" 30 || fail "the worker did not start $job: $(cat "$WORK/$log")"
  kill -9 "$SERVER"
  wait_log "$WORK/$log" "the upload of $job failed" 60 ||
    fail "the worker did not try to deliver $job: $(cat "$WORK/$log")"
  kill -9 "$w"
  wait_exit "$w" 10 || fail "the killed worker is still there"
  ls "$wd"/result-*.h5 > /dev/null 2>&1 || fail "no kept result in $wd: $(ls -A "$wd")"
  start_server 6 "$n"
}
# 2a. Restarted while the server still holds the lease: delivered, one attempt.
JOB2=$("$CLIENT" submit "$WORK/short.toml" | awk '{print $1}')/jobs/0
kill_before_delivery "$JOB2" "$WORK/wd2" killed2.log 3
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --idle-exit 1 --work-dir "$WORK/wd2" \
  > "$WORK/worker2.log" 2>&1 || fail "the restarted worker failed: $(cat "$WORK/worker2.log")"
grep -q "delivered the kept result of $JOB2" "$WORK/worker2.log" ||
  fail "the kept result was not delivered: $(cat "$WORK/worker2.log")"
"$CLIENT" status "$JOB2" > "$WORK/job2.txt"
grep -q succeeded "$WORK/job2.txt" || fail "the delivered job: $(cat "$WORK/job2.txt")"
[ "$(grep -c "  attempt " "$WORK/job2.txt")" = 1 ] || fail "the delivery cost an attempt: $(cat "$WORK/job2.txt")"
[ -z "$(ls -A "$WORK/wd2")" ] || fail "files left in the work folder: $(ls -A "$WORK/wd2")"
"$CLIENT" download "$JOB2" -o "$WORK/dl2" > /dev/null || fail "download of the delivered result"

# 2b. Restarted after the lease expired: the stale result is deleted, the job runs again.
sed -e 's/^seed = \[1\]/seed = [2]/' "$WORK/short.toml" > "$WORK/short2.toml"
JOB3=$("$CLIENT" submit "$WORK/short2.toml" | awk '{print $1}')/jobs/0
kill_before_delivery "$JOB3" "$WORK/wd3" killed3.log 4
wait_state "$JOB3" queued 60 || fail "the lease of $JOB3 did not expire: $("$CLIENT" status "$JOB3")"
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd3" \
  > "$WORK/worker3.log" 2>&1 || fail "the restarted worker failed: $(cat "$WORK/worker3.log")"
grep -q "deleted the kept result .*no longer holds its lease" "$WORK/worker3.log" ||
  fail "the stale kept result was not deleted: $(cat "$WORK/worker3.log")"
grep -q "$JOB3 done" "$WORK/worker3.log" || fail "the job did not run again: $(cat "$WORK/worker3.log")"
[ -z "$(ls -A "$WORK/wd3")" ] || fail "files left in the work folder: $(ls -A "$WORK/wd3")"

# --- 3. jobs that do not fit a worker ------------------------------------------
# 3a. Above the worker's --max-memory: never leased to it, no attempt spent;
# a worker with room runs it.
sed -e 's/^seed = \[1\]/seed = [3]/' "$WORK/short.toml" > "$WORK/short3.toml"
JOB4=$("$CLIENT" submit "$WORK/short3.toml" | awk '{print $1}')/jobs/0
"$CLIENT" status "$JOB4" | grep -q "needs .* particles, about .* of memory (estimate)" ||
  fail "status shows no estimate: $("$CLIENT" status "$JOB4")"
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --idle-exit 2 --max-memory 1M \
  > "$WORK/worker4.log" 2>&1 || fail "the small worker failed: $(cat "$WORK/worker4.log")"
grep -q "jobs up to 1.00 MiB of memory" "$WORK/worker4.log" || fail "worker4: $(cat "$WORK/worker4.log")"
grep -q "running sweeps/" "$WORK/worker4.log" && fail "a job above --max-memory was run: $(cat "$WORK/worker4.log")"
"$CLIENT" status "$JOB4" > "$WORK/job4.txt"
grep -q "queued  attempts 0 of" "$WORK/job4.txt" || fail "the refused job spent an attempt: $(cat "$WORK/job4.txt")"
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once \
  > "$WORK/worker5.log" 2>&1 || fail "the big worker failed: $(cat "$WORK/worker5.log")"
"$CLIENT" status "$JOB4" | grep -q "succeeded  attempts 1 of" || fail "after the big worker: $("$CLIENT" status "$JOB4")"

# 3b. An allocation that fails while the job runs fails the job at once, for
# good, naming what ran out (it was retryable: every attempt on every worker
# died the same way). The server and the worker accept it by the numbers;
# the worker's address space is capped at 1 GiB.
kill -TERM "$SERVER"; wait_exit "$SERVER" 20 || true
"$BIN/wetbed-server" --data-dir "$DATA" --listen "$ADDR" --lease-seconds 6 --max-job-memory 4T >> "$WORK/server.log" 2>&1 &
SERVER=$!
PIDS+=("$SERVER")
wait_log "$WORK/server.log" "jobs above 4.00 TiB" 20 || fail "the server with --max-job-memory 4T: $(tail -3 "$WORK/server.log")"
for _ in $(seq 1 100); do [ "$(grep -c listening "$WORK/server.log")" -ge 6 ] && break; sleep 0.1; done
cat > "$WORK/huge.toml" <<'TOML'
name = "huge"
[scene]
preset = "fluidized"
Nx = 1024
Ny = 1024
Nz = 1024
cell_size = 0.00015
phi = 1e-7
t_end = 0.001
TOML
JOB5=$("$CLIENT" submit "$WORK/huge.toml" | awk '{print $1}')/jobs/0
(ulimit -v 1048576; exec "$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once \
  --max-memory 4T > "$WORK/worker6.log" 2>&1) || fail "the capped worker failed: $(cat "$WORK/worker6.log")"
"$CLIENT" status "$JOB5" > "$WORK/job5.txt"
grep -q "failed  attempts 1 of 3" "$WORK/job5.txt" || fail "out of memory was retried: $(cat "$WORK/job5.txt"; cat "$WORK/worker6.log")"
grep -q "failure: solver error: out of memory (an allocation failed): the scene needs 227 particles, 1,073,741,824 cells" \
  "$WORK/job5.txt" || fail "the failure does not name what ran out: $(cat "$WORK/job5.txt")"

echo "E2E resilience: all cases passed"
