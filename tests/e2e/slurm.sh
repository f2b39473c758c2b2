#!/usr/bin/env bash
# End-to-end test of wetbed workers under Slurm (issue 7), on a private
# one-node cluster on localhost (scripts/slurm/local-cluster.sh). Usage:
# slurm.sh BIN_DIR. Needs root and Debian's slurmctld, slurmd, slurm-client
# and munge (scripts/setup.sh installs them); exits 77 (skipped) without them.
# Cases:
#   A. a sweep of small scenes drained by a Slurm array of two workers; the
#      attempts record the array's job id and task ids;
#   B. a worker's Slurm job cancelled (scancel) mid-scene: it checkpoints and
#      gives the job back; the next worker resumes it and is then SIGKILLed (a
#      lost node): its lease expires and the job resumes from the latest
#      periodic checkpoint on a third worker; the result equals an
#      uninterrupted run's, bitwise;
#   C. walltime: the running worker's time limit is cut to one minute, Slurm
#      sends the warning signal (--signal=B:USR1@60), the worker checkpoints,
#      gives the job back and exits; the next worker resumes it; same result;
#   and the daemons are stopped by pid at the end, whatever happened.
# Every wait is bounded.
set -euo pipefail
BIN=$(cd "$1" && pwd)
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
CLUSTER_SCRIPT=$ROOT/scripts/slurm/local-cluster.sh
PY=/usr/bin/python3

if [ "$(id -u)" != 0 ] || ! command -v slurmctld > /dev/null || ! command -v slurmd > /dev/null ||
  ! command -v sbatch > /dev/null || ! command -v munged > /dev/null; then
  echo "SKIP: needs root and slurmctld, slurmd, slurm-client, munge (scripts/setup.sh installs them)"
  exit 77
fi

WORK=$(mktemp -d /tmp/wetbed-slurm.XXXXXX)
PIDS=()
cleanup() {
  local rc=$?
  if [ "$rc" != 0 ]; then
    echo "--- server log" >&2; tail -30 "$WORK/server.log" >&2 || true
    for f in "$WORK"/out/*.log; do [ -f "$f" ] && { echo "--- $f" >&2; tail -15 "$f" >&2; }; done
    echo "--- slurmctld log" >&2; tail -15 "$WORK/cluster/log/slurmctld.log" >&2 || true
  fi
  scancel --full --signal=KILL --user=root > /dev/null 2>&1 || true
  "$CLUSTER_SCRIPT" stop "$WORK/cluster" || true
  for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  [ -n "${E2E_KEEP:-}" ] || rm -rf "$WORK"
  exit "$rc"
}
trap cleanup EXIT
fail() { echo "E2E SLURM FAIL: $*" >&2; exit 1; }

# Waits up to $1 seconds for the command "$2..." to succeed.
wait_for() {
  local limit=$1
  shift
  local end=$((SECONDS + limit))
  until "$@" > /dev/null 2>&1; do
    [ $SECONDS -lt $end ] || return 1
    sleep 0.5
  done
}

"$CLUSTER_SCRIPT" start "$WORK/cluster" "$(nproc)" || fail "the local cluster did not start"
eval "$("$CLUSTER_SCRIPT" env "$WORK/cluster")"

PORT=$((20000 + RANDOM % 20000))
ADDR=127.0.0.1:$PORT
DATA=$WORK/data
mkdir -p "$DATA" "$WORK/out"
"$BIN/wetbed-server" --data-dir "$DATA" --listen "$ADDR" --lease-seconds 6 > "$WORK/server.log" 2>&1 &
PIDS+=("$!")
wait_for 10 grep -q listening "$WORK/server.log" || fail "server did not start"
export WETBED_SERVER=$ADDR
export WETBED_TOKEN=$(cat "$DATA/client.token")
CLIENT="$BIN/wetbed"
workers() {  # workers NAME COUNT [extra options]: submits an array, prints its id
  local name=$1 count=$2
  shift 2
  "$CLIENT" workers slurm --server "$ADDR" --count "$count" --cpus-per-worker 1 \
    --worker-token-file "$DATA/worker.token" --job-name "$name" --output "$WORK/out/$name-%A_%a.log" "$@"
}
in_queue() { [ -n "$(squeue -h -j "$1" 2>/dev/null)" ]; }
sweep_done() { "$CLIENT" status "$1" | head -1 | grep -q "succeeded"; }

# The token must not be in the batch script.
workers dry 1 --dry-run > "$WORK/dry.txt"
grep -q -- "--signal=B:USR1@120" "$WORK/dry.txt" || fail "dry run: no walltime signal"
! grep -qF "$(cat "$DATA/worker.token")" "$WORK/dry.txt" || fail "dry run: the worker token is in the batch script"

# --- A: two workers drain a sweep ------------------------------------------------
cat > "$WORK/pairs.toml" <<'TOML'
name = "slurm-pairs"
[scene]
preset = "binary-collision"
[sweep]
normal_speed = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
TOML
SWEEP_A=$("$CLIENT" submit "$WORK/pairs.toml" | awk '{print $1}')
ARRAY_A=$(workers drain 2 --idle-exit 3)
[[ $ARRAY_A =~ ^[0-9]+$ ]] || fail "workers slurm printed '$ARRAY_A', not a job id"
wait_for 180 sweep_done "$SWEEP_A" || fail "A: the sweep did not finish: $("$CLIENT" status "$SWEEP_A")"
for k in 0 1 2 3 4 5; do
  "$CLIENT" status "$SWEEP_A/jobs/$k" | grep -q "(slurm ${ARRAY_A}_[01])" ||
    fail "A: job $k has no Slurm array id: $("$CLIENT" status "$SWEEP_A/jobs/$k")"
done
wait_for 60 bash -c "! squeue -h -j $ARRAY_A | grep -q ." || fail "A: the workers did not leave the queue"
echo "A: $SWEEP_A drained by Slurm array $ARRAY_A"

# --- A2: the documented batch template, submitted with sbatch by hand -----------
sed 's/name = "slurm-pairs"/name = "slurm-template"/; s/normal_speed = .*/normal_speed = [0.15, 0.25]/' \
  "$WORK/pairs.toml" > "$WORK/template.toml"
SWEEP_T=$("$CLIENT" submit "$WORK/template.toml" | awk '{print $1}')
ARRAY_T=$(env -u WETBED_TOKEN PATH="$BIN:$PATH" WETBED_SERVER="$ADDR" WETBED_WORKER_TOKEN_FILE="$DATA/worker.token" \
  sbatch --parsable --export=ALL --array=0-0 --cpus-per-task=1 --time=00:05:00 \
  --output="$WORK/out/template-%A_%a.log" "$ROOT/scripts/slurm/wetbed-workers.sbatch")
wait_for 120 sweep_done "$SWEEP_T" || fail "A2: the template's worker did not drain its sweep: $("$CLIENT" status "$SWEEP_T")"
scancel "$ARRAY_T"   # it would wait 300 s for more work
wait_for 60 bash -c "! squeue -h -j $ARRAY_T | grep -q ." || fail "A2: the template's worker did not stop on scancel"
echo "A2: $SWEEP_T drained by the template's array $ARRAY_T"

# --- the long scene, and its uninterrupted reference ---------------------------
# 707 wet particles (Bo 10) in 4 x 16 x 4 cells: about a minute on one core.
# It must last well over 30 s: Slurm checks time limits (and sends the
# warning) only every 30 s, and case C's job must still be running then.
scene_lines() {
  cat <<'TOML'
preset = "fluidized"
phi = 0.05
Bo = 10.0
Lambda = 0.0061
cell_size = 4.4515e-4
Nx = 4
Ny = 16
Nz = 4
t_end = 0.6
output_every = 100
filter_cells = "1 3"
filter_every = 0.05
seed = 11
TOML
}
scene_lines > "$WORK/long.toml"
OMP_NUM_THREADS=1 "$BIN/wetbed-worker" run "$WORK/long.toml" --out "$WORK/reference.h5" --threads 1 \
  > "$WORK/out/reference.log" 2>&1 &
REF=$!
PIDS+=("$REF")
# B and C run the same scene: reuse = false, so that neither takes the other's
# checkpoint or result (issue 25) and each resumes only from its own.
long_sweep() {  # long_sweep NAME CHECKPOINT_EVERY_MIN [PRIORITY]
  printf 'name = "%s"\ncheckpoint_every = %s\npriority = %s\nreuse = false\n[scene]\n' "$1" "$2" "${3:-0}"
  scene_lines
}

# --- B: scancel mid-scene, then the next worker's node lost --------------------
# B1: plain scancel: Slurm sends SIGTERM; the worker checkpoints, gives the job
#     back and exits. B2: the worker that resumed it is SIGKILLed (as if its
#     node died): its lease expires, and the job resumes again from the latest
#     periodic checkpoint.
long_sweep slurm-kill 0.05 > "$WORK/kill.toml"   # a checkpoint every 3 s
SWEEP_B=$("$CLIENT" submit "$WORK/kill.toml" | awk '{print $1}')
JOB_B=$SWEEP_B/jobs/0
has_checkpoint() { "$CLIENT" status "$JOB_B" | grep -Eq 'checkpoint at t = 0\.[0-9]*[1-9]'; }
checkpoint_time() { "$CLIENT" status "$JOB_B" | sed -n 's/.*checkpoint at t = \([0-9.e-]*\) s.*/\1/p'; }
ARRAY_B1=$(workers cancelled 1 --idle-exit 2)
wait_for 120 has_checkpoint || fail "B1: no checkpoint was uploaded: $("$CLIENT" status "$JOB_B")"
scancel "$ARRAY_B1"
wait_for 60 bash -c "'$CLIENT' status '$JOB_B' | grep -q 'attempt 1: .*  released .*(SIGTERM)'" ||
  fail "B1: scancel did not make the worker give the job back: $("$CLIENT" status "$JOB_B")"
T1=$(checkpoint_time)
echo "B1: worker $ARRAY_B1 cancelled; checkpoint at t = $T1 s"
ARRAY_B2=$(workers lost 1 --idle-exit 2)
wait_for 120 bash -c "[ \"\$('$CLIENT' status '$JOB_B' | sed -n 's/.*checkpoint at t = \\([0-9.e-]*\\) s.*/\\1/p')\" != '$T1' ]" ||
  fail "B2: the resumed worker uploaded no checkpoint: $("$CLIENT" status "$JOB_B")"
"$CLIENT" status "$JOB_B" | grep -q "attempt 2: .*resumed" || fail "B2: attempt 2 did not resume: $("$CLIENT" status "$JOB_B")"
LOST_PID=$(sed -n 's/.*(pid \([0-9]*\)).*/\1/p' "$WORK"/out/lost-*.log | head -1)
[ -n "$LOST_PID" ] || fail "B2: the worker did not log its pid"
kill -9 "$LOST_PID"
wait_for 60 bash -c "'$CLIENT' status '$JOB_B' | grep -q 'attempt 2: .*  lease expired '" ||
  fail "B2: the lost worker's lease did not expire: $("$CLIENT" status "$JOB_B")"
echo "B2: worker $ARRAY_B2 (pid $LOST_PID) killed; checkpoint at t = $(checkpoint_time) s"

# --- C: walltime -> warning signal -> checkpoint, give back, exit -----------------
# Priority 10: its worker takes it before job B, queued again after B2.
long_sweep slurm-walltime 60 10 > "$WORK/walltime.toml"   # only the walltime checkpoint
SWEEP_C=$("$CLIENT" submit "$WORK/walltime.toml" | awk '{print $1}')
JOB_C=$SWEEP_C/jobs/0
ARRAY_C=$(workers walltime 1 --time 00:10:00 --signal-seconds 60 --idle-exit 2)
wait_for 60 bash -c "'$CLIENT' status '$JOB_C' | grep -q running" || fail "C: the job did not start"
sleep 2
# The limit now ends within a minute, inside the warning window: Slurm signals.
scontrol update JobId="${ARRAY_C}_0" TimeLimit=1 || scontrol update JobId="$ARRAY_C" TimeLimit=1
wait_for 100 bash -c "'$CLIENT' status '$JOB_C' | grep -q '  released .*walltime warning'" ||
  fail "C: the worker did not give the job back on the walltime warning: $("$CLIENT" status "$JOB_C")"
"$CLIENT" status "$JOB_C" | grep -q "checkpoint at t = " || fail "C: no checkpoint at the walltime"
wait_for 30 bash -c "! squeue -h -j $ARRAY_C | grep -q ." || fail "C: the worker did not exit after the warning"
echo "C: worker $ARRAY_C gave the job back; checkpoint at t = $("$CLIENT" status "$JOB_C" | sed -n 's/.*checkpoint at t = \([0-9.e-]*\) s.*/\1/p') s"

# --- both resume on new workers ------------------------------------------------
ARRAY_R=$(workers resume 2 --idle-exit 3)
wait_for 600 sweep_done "$SWEEP_B" || fail "B: not finished after resuming: $("$CLIENT" status "$JOB_B")"
wait_for 600 sweep_done "$SWEEP_C" || fail "C: not finished after resuming: $("$CLIENT" status "$JOB_C")"
for j in "$JOB_B" "$JOB_C"; do
  st=$("$CLIENT" status "$j")
  echo "$st" | grep -Eq "attempt [23]: .*\(slurm ${ARRAY_R}_[01]\).*succeeded  t 0\.[0-9]*[1-9][0-9]* -> 0\.6 s  resumed" ||
    fail "$j: the last attempt did not resume from t > 0 on array $ARRAY_R: $st"
done
"$CLIENT" status "$JOB_B" | grep -q "resumed 2 times from a checkpoint" || fail "B is not shown as resumed twice"
"$CLIENT" status "$JOB_C" | grep -q "resumed 1 time from a checkpoint" || fail "C is not shown as resumed once"
"$CLIENT" status "$SWEEP_B" | grep -q "(resumed)" || fail "the sweep listing does not mark resumed jobs"

wait "$REF" || fail "the reference run failed: $(tail -3 "$WORK/out/reference.log")"
"$CLIENT" download "$JOB_B" -o "$WORK/dl-b" > /dev/null || fail "B: download"
"$CLIENT" download "$JOB_C" -o "$WORK/dl-c" > /dev/null || fail "C: download"
for f in "$WORK"/dl-b/*.h5 "$WORK"/dl-c/*.h5; do
  "$PY" "$ROOT/tests/e2e/same_result.py" "$WORK/reference.h5" "$f" || fail "$f differs from the uninterrupted run"
done
echo "B, C: resumed results equal the uninterrupted run"
echo "E2E SLURM OK"
