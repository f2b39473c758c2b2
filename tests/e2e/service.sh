#!/usr/bin/env bash
# End-to-end test of the service with real processes on loopback:
# server + workers + client. Usage: service.sh BIN_DIR
# Cases: submit -> lease -> run -> upload -> results and download match;
# a DEM-only job checkpointed by SIGTERM and resumed to the same result;
# a worker killed with SIGKILL mid-job -> its lease expires -> another worker
# completes the job, exactly one result; the server killed with SIGKILL and
# restarted -> the sweep and its results are still there; idempotent
# resubmission; the same sweep under another request id takes the stored
# results without a worker (byte-identical downloads), --no-reuse queues it;
# a malformed sweep is refused with line and key; a checkpoint
# on SIGTERM with checkpoint_every = 0; a result delivered after the server
# was down when the job ended; --work-dir left in place; the client's --json
# output of each command, and plot --x with a power of a key and its refusals;
# download's refusals: a job without a result (exit 4), a stored file that fails
# its checksum (6, nothing written), a file already there with other content
# (7, kept, unless --overwrite; identical content is left unchanged); TLS (fails
# instead of skipping without openssl when CI is set).
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e
mkdir -p "$DATA"

start_server() {
  "$BIN/wetbed-server" --data-dir "$DATA" --listen "$ADDR" --lease-seconds 3 > "$WORK/server.log" 2>&1 &
  SERVER=$!
  PIDS+=("$SERVER")
  for _ in $(seq 1 100); do
    grep -q "listening" "$WORK/server.log" 2>/dev/null && return 0
    sleep 0.1
  done
  cat "$WORK/server.log" >&2
  fail "server did not start"
}

start_server
export WETBED_SERVER=$ADDR
export WETBED_TOKEN=$(cat "$DATA/client.token")
[ "$(stat -c %a "$DATA/client.token")" = 600 ] || fail "client.token is not mode 0600"
CLIENT="$BIN/wetbed"

# jcheck WHAT FILE CODE [ARGS...]: runs the Python CODE with d = the JSON
# document in FILE (strict: NaN or Infinity refused) and, for newline-delimited
# JSON, lines = its lines parsed; ARGS are sys.argv[3:]. Fails with WHAT and
# the file when CODE raises (an assert).
jcheck() {
  local what=$1 file=$2
  shift 2
  /usr/bin/python3 -c '
import json, os, subprocess, sys
def strict(name): raise ValueError("not JSON: " + name)
text = open(sys.argv[1]).read()
try:
    d = json.loads(text, parse_constant=strict)
    lines = [d]
except json.JSONDecodeError:
    d = None
    lines = [json.loads(l, parse_constant=strict) for l in text.splitlines()]
exec(sys.argv[2])' "$file" "$@" || fail "$what: $(head -c 3000 "$file")"
}

# Waits (up to 10 s) until a job of sweep $1 is leased or running.
wait_running() {
  for _ in $(seq 1 100); do
    "$CLIENT" status "$1" | grep -q "leased\|running" && return 0
    sleep 0.1
  done
}
# Waits up to $2 seconds for process $1 to exit; fails (status 1) otherwise.
wait_exit() { timeout "$2" bash -c "while kill -0 $1 2>/dev/null; do sleep 0.2; done"; }

# start_worker VAR LOG [serve options]: a worker on the main server in the
# background, its output in $WORK/LOG, its pid in VAR and in PIDS (cleanup
# stops it).
start_worker() {
  local var=$1 log=$2
  shift 2
  "$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 "$@" > "$WORK/$log" 2>&1 &
  printf -v "$var" '%s' "$!"
  PIDS+=("$!")
}

# --- submit, run, results, download ---------------------------------------
cat > "$WORK/pairs.toml" <<'TOML'
name = "pairs"
[scene]
preset = "binary-collision"
[sweep]
normal_speed = [0.1, 0.2]
TOML
"$CLIENT" --json submit "$WORK/pairs.toml" > "$WORK/submit.json"
SWEEP=$(/usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["sweep"])' < "$WORK/submit.json") ||
  fail "submit --json: $(cat "$WORK/submit.json")"
[ "$SWEEP" = "sweeps/1" ] || fail "unexpected sweep name: $(cat "$WORK/submit.json")"
# The job count is the number of points in the sweep file.
SUBMIT_CHECK='
import tomllib
points = len(tomllib.load(open(sys.argv[3], "rb"))["sweep"]["normal_speed"])
assert points == 2 and d["jobs"] == points, (d, points)
assert d["display_name"] == "pairs" and d["duplicate_request"] is (sys.argv[4] == "again"), d
assert len(d["request_id"]) == 64, d'
jcheck "submit --json" "$WORK/submit.json" "$SUBMIT_CHECK" "$WORK/pairs.toml" first
AGAIN=$("$CLIENT" submit "$WORK/pairs.toml")
echo "$AGAIN" | grep -q "sweeps/1 (already submitted)" || fail "resubmission not idempotent: $AGAIN"
"$CLIENT" submit "$WORK/pairs.toml" --json > "$WORK/submit2.json" 2> /dev/null
jcheck "submit --json again" "$WORK/submit2.json" "$SUBMIT_CHECK" "$WORK/pairs.toml" again

start_worker W1 worker1.log --idle-exit 3
timeout 120 "$CLIENT" watch "$SWEEP" --interval 0.5 > "$WORK/watch.log" || fail "watch did not end cleanly: $(tail -5 "$WORK/watch.log")"
"$CLIENT" results "$SWEEP" --format csv > "$WORK/results.csv"
[ "$(grep -c SUCCEEDED "$WORK/results.csv")" = 2 ] || fail "results: $(cat "$WORK/results.csv")"
head -1 "$WORK/results.csv" | grep -q "restitution" || fail "results lack restitution: $(head -1 "$WORK/results.csv")"
"$CLIENT" download "$SWEEP" -o "$WORK/dl" > "$WORK/dl.log"
[ "$(ls "$WORK/dl" | grep -c '\.h5$')" = 2 ] || fail "download: $(cat "$WORK/dl.log")"
wait "$W1" || true
"$CLIENT" plot "$SWEEP" --x normal_speed --y restitution -o "$WORK/plot.png" > /dev/null || fail "plot"
[ "$(head -c 4 "$WORK/plot.png" | od -An -c | tr -d ' ')" = "211PNG" ] || fail "plot is not a PNG"

# --- --json: machine-readable output of each command -------------------------
"$CLIENT" --json watch "$SWEEP" --interval 0.1 > "$WORK/watch.json" || fail "watch --json: $(cat "$WORK/watch.json")"
jcheck "watch --json" "$WORK/watch.json" '
last = lines[-1]
assert last["sweep"] == "sweeps/1" and last["done"] is True, last
assert last["total"] == last["finished"] == 2 and last["failed"] == 0 and last["fraction"] == 1, last
assert [j["state"] for j in last["jobs"]] == ["SUCCEEDED", "SUCCEEDED"], last'
"$CLIENT" --json status > "$WORK/status-all.json"
jcheck "status --json" "$WORK/status-all.json" '
assert [s["name"] for s in d["sweeps"]] == ["sweeps/1"], d
assert d["sweeps"][0]["job_counts"]["succeeded"] == 2, d'
"$CLIENT" status "$SWEEP" --json > "$WORK/status.json"
jcheck "status SWEEP --json" "$WORK/status.json" '
import datetime
assert d["name"] == "sweeps/1" and d["state"] == "SUCCEEDED" and d["axis_keys"] == ["normal_speed"], d
n = d["job_counts"]
assert n["succeeded"] == n["total"] == len(d["jobs"]) == 2 and n["queued"] == n["failed"] == 0, n
assert all(j["state"] == "SUCCEEDED" and j["result"]["file_size_bytes"] > 0 for j in d["jobs"]), d["jobs"]
assert sorted(j["point"]["normal_speed"] for j in d["jobs"]) == [0.1, 0.2], d["jobs"]
datetime.datetime.fromisoformat(d["create_time"].replace("Z", "+00:00"))'
"$CLIENT" --json status "$SWEEP/jobs/1" > "$WORK/status-job.json"
jcheck "status JOB --json" "$WORK/status-job.json" '
assert d["name"] == "sweeps/1/jobs/1" and d["state"] == "SUCCEEDED" and d["point"] == {"normal_speed": 0.2}, d
assert [a["outcome"] for a in d["attempts"]] == ["SUCCEEDED"] and d["attempts"][0]["end_time"], d["attempts"]
assert "binary-collision" in d["scene_toml"] and d["result"]["numbers"]["restitution"] > 0, d'
"$CLIENT" --json results "$SWEEP" > "$WORK/results.json"
"$CLIENT" results "$SWEEP" --format json | cmp -s - "$WORK/results.json" || fail "results --json differs from --format json"
jcheck "results --json" "$WORK/results.json" '
assert [r["job"] for r in d] == ["sweeps/1/jobs/0", "sweeps/1/jobs/1"], d
assert all(r["state"] == "SUCCEEDED" and 0 < r["restitution"] <= 1 for r in d), d'
set +e
MSG=$("$CLIENT" --json results "$SWEEP" --format csv 2>&1); RC=$?
set -e
[ "$RC" = 2 ] && echo "$MSG" | grep -q -- "--json and --format csv" || fail "results --json --format csv: exit $RC ($MSG)"
# download: the sha256 of each file is that of the file written; again: unchanged.
DL_CHECK='
for f in d["files"]:
    sha = subprocess.check_output(["sha256sum", f["path"]]).split()[0].decode()
    assert f["status"] == sys.argv[3] and f["state"] == "SUCCEEDED" and f["exit_code"] == 0, f
    assert f["sha256"] == sha and f["bytes"] == os.path.getsize(f["path"]) > 0, (f, sha)
assert sorted(os.path.basename(f["path"]) for f in d["files"]) == ["sweeps-1-jobs-0.h5", "sweeps-1-jobs-1.h5"], d'
"$CLIENT" --json download "$SWEEP" -o "$WORK/dl-json" > "$WORK/dl.json" || fail "download --json"
jcheck "download --json" "$WORK/dl.json" "$DL_CHECK" written
"$CLIENT" download "$SWEEP" -o "$WORK/dl-json" --json > "$WORK/dl2.json" || fail "download --json again"
jcheck "download --json again" "$WORK/dl2.json" "$DL_CHECK" unchanged
# A local folder name that is not UTF-8 still gives valid JSON (U+FFFD in its place).
BADDIR="$WORK/$(printf 'dl-\377')"
"$CLIENT" --json download "$SWEEP/jobs/0" -o "$BADDIR" > "$WORK/dl3.json" || fail "download --json into a non-UTF-8 folder"
/usr/bin/python3 -c '
import json, sys
d = json.loads(open(sys.argv[1], "rb").read().decode("utf-8"))  # strict: fails on invalid UTF-8
assert "\ufffd" in d["files"][0]["path"], d' "$WORK/dl3.json" || fail "download --json with a non-UTF-8 folder: $(cat "$WORK/dl3.json")"
# plot --x with a power of the (only) swept key: x is normal_speed squared.
"$CLIENT" --json plot "$SWEEP" --x 'normal_speed^2' --y restitution -o "$WORK/plot2.png" > "$WORK/plot.json" ||
  fail "plot --x normal_speed^2"
[ "$(head -c 4 "$WORK/plot2.png" | od -An -c | tr -d ' ')" = "211PNG" ] || fail "plot normal_speed^2 is not a PNG"
jcheck "plot --json" "$WORK/plot.json" '
rows = {r["job"]: r for r in json.load(open(sys.argv[3]))}
assert d["file"].endswith("plot2.png") and d["x"] == "normal_speed^2" and len(d["points"]) == 2, d
for p in d["points"]:
    r = rows[p["job"]]
    assert abs(p["x"] - r["normal_speed"] ** 2) < 1e-15 and p["y"] == r["restitution"], (p, r)
assert d["points"][0]["x"] < d["points"][1]["x"], d' "$WORK/results.json"
set +e
MSG=$("$CLIENT" plot "$SWEEP" --x 'normal_speed*Bo^0.25' --y restitution -o "$WORK/bad.png" 2>&1); RC=$?
set -e
[ "$RC" = 2 ] && echo "$MSG" | grep -q "'Bo' is not a swept key.*normal_speed" || fail "plot unknown key: exit $RC ($MSG)"
set +e
MSG=$("$CLIENT" plot "$SWEEP" --x 'normal_speed^*2' --y restitution -o "$WORK/bad.png" 2>&1); RC=$?
set -e
[ "$RC" = 2 ] && echo "$MSG" | grep -q "expected a number after '^' at character 14" || fail "plot malformed: exit $RC ($MSG)"
[ ! -e "$WORK/bad.png" ] || fail "a refused plot wrote its file"
set +e
"$CLIENT" --json workers slurm --server "$ADDR" --count 1 --dry-run > /dev/null 2>&1; RC=$?
set -e
[ "$RC" = 2 ] || fail "workers slurm --json: exit $RC"

# --- malformed input is refused and changes nothing -----------------------
printf 'name = "bad"\n[scene]\npreset = "binary-collision"\nmu_pp = 20\n' > "$WORK/bad.toml"
set +e
MSG=$("$CLIENT" submit "$WORK/bad.toml" 2>&1); RC=$?
set -e
[ "$RC" = 3 ] || fail "bad sweep: exit $RC ($MSG)"
echo "$MSG" | grep -q "mu_pp" || fail "bad sweep message lacks the key: $MSG"
[ "$("$CLIENT" status | wc -l)" = 1 ] || fail "a refused sweep was stored"
set +e
WETBED_TOKEN=wrong "$CLIENT" status > /dev/null 2>&1; RC=$?
set -e
[ "$RC" = 5 ] || fail "wrong token: exit $RC"

# --- the same sweep again: its jobs take the stored results at submission, with
# no worker running (issue 25); the files downloaded are the first run's bytes.
# --no-reuse queues it to run again (cancelled here: no worker runs now).
REUSE=$("$CLIENT" submit --request-id pairs-again "$WORK/pairs.toml")
echo "$REUSE" | grep -q "2 jobs, 2 reused from earlier results" || fail "resubmission not reused: $REUSE"
REUSED=$(echo "$REUSE" | awk '{print $1}')
"$CLIENT" status "$REUSED" | head -1 | grep -q succeeded || fail "reused sweep: $("$CLIENT" status "$REUSED")"
"$CLIENT" status "$REUSED" | grep -q "$REUSED/jobs/1 .*(reused from sweeps/1/jobs/1)" ||
  fail "the sweep listing does not mark reused jobs: $("$CLIENT" status "$REUSED")"
"$CLIENT" status "$REUSED/jobs/0" | grep -q "reused from sweeps/1/jobs/0" ||
  fail "status JOB does not say where the result came from: $("$CLIENT" status "$REUSED/jobs/0")"
"$CLIENT" --json status "$REUSED/jobs/0" > "$WORK/reused.json"
jcheck "status --json of a reused job" "$WORK/reused.json" '
assert d["state"] == "SUCCEEDED" and d["reused_from"] == "sweeps/1/jobs/0", d
assert d["attempt_count"] == 0 and d["attempts"] == [], d'
"$CLIENT" download "$REUSED" -o "$WORK/dl-reused" > /dev/null || fail "download of the reused sweep"
for k in 0 1; do
  cmp -s "$WORK/dl-reused/${REUSED//\//-}-jobs-$k.h5" "$WORK/dl/sweeps-1-jobs-$k.h5" ||
    fail "the reused job $k's file differs from the first run's: $(ls "$WORK/dl-reused")"
done
NOREUSE=$("$CLIENT" submit --no-reuse "$WORK/pairs.toml")
! echo "$NOREUSE" | grep -q "reused" || fail "--no-reuse reused: $NOREUSE"
"$CLIENT" status "${NOREUSE%% *}" | grep -q "2 queued" || fail "--no-reuse: $("$CLIENT" status "${NOREUSE%% *}")"
"$CLIENT" cancel "${NOREUSE%% *}" > /dev/null

# --- a job the solver cannot continue fails at once, with the solver's message --
cat > "$WORK/blow.toml" <<'TOML'
name = "blow"
max_attempts = 3
[scene]
preset = "homogeneous-cooling"
phi = 0.3
Lx = 0.003
Ly = 0.003
Lz = 0.003
dt_p = 5.5e-5
allow_large_dt = true
t_end = 0.2
TOML
BLOW=$("$CLIENT" submit "$WORK/blow.toml" | awk '{print $1}')
start_worker WB workerb.log --once
set +e
timeout 60 "$CLIENT" watch "$BLOW" --interval 0.2 > "$WORK/watchb.log"
RC=$?
set -e
[ "$RC" = 1 ] || fail "watch of a failed sweep: exit $RC (expected 1): $(tail -3 "$WORK/watchb.log")"
"$CLIENT" --json status "$BLOW/jobs/0" > "$WORK/blow.json"
jcheck "status --json of the solver-error job" "$WORK/blow.json" '
assert d["state"] == "FAILED", d["state"]
assert d["attempt_count"] == 1, d  # a solver error is not retried
assert "solver error" in d["failure_reason"] and "step " in d["failure_reason"], d["failure_reason"]'

# --- a worker killed mid-job: the lease expires, another worker finishes --
cat > "$WORK/slow.toml" <<'TOML'
name = "slow"
[scene]
preset = "fluidized"
cell_size = 4.4515e-4
Nx = 4
Ny = 16
Nz = 4
t_end = 0.3
output_every = 100
TOML
SLOW=$("$CLIENT" submit "$WORK/slow.toml" | awk '{print $1}')
start_worker W2 worker2.log --once
wait_running "$SLOW"
sleep 1
kill -9 "$W2" || fail "the first worker finished before it could be killed (make the slow scene longer)"
start_worker W3 worker3.log --once
timeout 180 "$CLIENT" watch "$SLOW" --interval 0.5 > "$WORK/watch2.log" || fail "slow sweep did not finish: $(tail -5 "$WORK/watch2.log")"
"$CLIENT" status "$SLOW/jobs/0" > "$WORK/job.log"
grep -q "succeeded" "$WORK/job.log" || fail "slow job: $(cat "$WORK/job.log")"
[ "$(grep -c "attempt " "$WORK/job.log")" = 2 ] || fail "expected two attempts: $(cat "$WORK/job.log")"
"$CLIENT" --json status "$SLOW/jobs/0" > "$WORK/job.json"
jcheck "status --json of the killed worker's job" "$WORK/job.json" '
assert d["state"] == "SUCCEEDED" and d["attempt_count"] == 2, d
assert [a["outcome"] for a in d["attempts"]] == ["LEASE_EXPIRED", "SUCCEEDED"], d["attempts"]
assert d["attempts"][0]["end_time"] <= d["attempts"][1]["start_time"], d["attempts"]
assert d["attempts"][0]["worker_id"] != d["attempts"][1]["worker_id"], d["attempts"]'
[ "$(ls "$DATA"/results/*/* 2>/dev/null | wc -l)" -ge 3 ] || fail "result files: $(ls -R "$DATA/results")"

# --- cancel reaches a running worker ---------------------------------------
# --no-reuse from here on: the same scene as $SLOW, run again.
CANC=$("$CLIENT" submit --no-reuse --request-id cancel-case "$WORK/slow.toml" | awk '{print $1}')
start_worker W4 worker4.log --once
wait_running "$CANC"
"$CLIENT" cancel "$CANC/jobs/0" --json > "$WORK/cancel.json" || fail "cancel"
# A leased job is cancelled at the worker's next heartbeat: the answer may
# still show it leased or running.
jcheck "cancel --json" "$WORK/cancel.json" '
assert d["name"] == sys.argv[3] + "/jobs/0" and d["state"] in ("LEASED", "RUNNING", "CANCELLED"), d' "$CANC"
wait_exit "$W4" 30 || fail "the worker did not stop after cancel"
"$CLIENT" status "$CANC/jobs/0" | grep -q cancelled || fail "cancelled job: $("$CLIENT" status "$CANC/jobs/0")"
"$CLIENT" status "$CANC/jobs/0" --json > "$WORK/cancelled.json"
jcheck "status --json of the cancelled job" "$WORK/cancelled.json" '
assert d["state"] == "CANCELLED" and d["failure_reason"] and d["result"] is None, d
assert [a["outcome"] for a in d["attempts"]] == ["CANCELLED"], d["attempts"]'

# --- download's refusals: a job without a result (exit 4), a stored file that
# no longer matches its checksum (6), a file already there with other content
# (7 unless --overwrite). No worker runs here; $SWEEP's two jobs SUCCEEDED and
# $WORK/dl holds their files as first downloaded.
for case in "$CANC/jobs/0:cancelled" "$BLOW/jobs/0:failed"; do
  job=${case%:*} state=${case#*:}
  set +e
  MSG=$("$CLIENT" download "$job" -o "$WORK/dl-none" 2>&1); RC=$?
  set -e
  [ "$RC" = 4 ] && echo "$MSG" | grep -q "$job is $state: no result to download" ||
    fail "download of the $state job $job: exit $RC (expected 4) ($MSG)"
done
[ ! -e "$WORK/dl-none" ] || fail "a download without a result made its folder: $(ls -A "$WORK/dl-none")"

# 6: one byte flipped in the middle of the server's copy of $SWEEP/jobs/1 (same
# size, so only the checksum can tell). Nothing is written: neither the file
# nor a temporary one, and a file already there is kept even with --overwrite.
STORED=$DATA/results/${SWEEP#sweeps/}/1.h5
[ -f "$STORED" ] || fail "no stored result at $STORED: $(ls -R "$DATA/results")"
cp "$STORED" "$WORK/stored-1.h5"
/usr/bin/python3 -c '
import os, sys
n = os.path.getsize(sys.argv[1])
with open(sys.argv[1], "r+b") as f:
    f.seek(n // 2)
    b = f.read(1)
    f.seek(n // 2)
    f.write(bytes([b[0] ^ 0xFF]))' "$STORED"
[ "$(stat -c %s "$STORED")" = "$(stat -c %s "$WORK/stored-1.h5")" ] || fail "the corruption changed the stored file's size"
! cmp -s "$STORED" "$WORK/stored-1.h5" || fail "the stored file was not corrupted"
set +e
MSG=$("$CLIENT" download "$SWEEP/jobs/1" -o "$WORK/dl-bad" 2>&1); RC=$?
set -e
[ "$RC" = 6 ] && echo "$MSG" | grep -q "$SWEEP/jobs/1: the file does not match its checksum.*nothing written" ||
  fail "download of a corrupted result: exit $RC (expected 6) ($MSG)"
[ -d "$WORK/dl-bad" ] && [ -z "$(ls -A "$WORK/dl-bad")" ] ||
  fail "a download that failed its checksum left files: $(ls -A "$WORK/dl-bad" 2>&1)"
set +e
"$CLIENT" --json download "$SWEEP/jobs/1" -o "$WORK/dl-bad" > "$WORK/dl-bad.json" 2> /dev/null; RC=$?
set -e
[ "$RC" = 6 ] || fail "download --json of a corrupted result: exit $RC (expected 6)"
jcheck "download --json of a corrupted result" "$WORK/dl-bad.json" '
[f] = d["files"]
assert f["job"] == "sweeps/1/jobs/1" and f["status"] == "error" and f["exit_code"] == 6, f'
[ -z "$(ls -A "$WORK/dl-bad")" ] || fail "download --json of a corrupted result left files: $(ls -A "$WORK/dl-bad")"
printf 'an older file\n' > "$WORK/dl-bad/sweeps-1-jobs-1.h5"
OLD_SHA=$(sha256sum < "$WORK/dl-bad/sweeps-1-jobs-1.h5")
set +e
MSG=$("$CLIENT" download "$SWEEP/jobs/1" -o "$WORK/dl-bad" --overwrite 2>&1); RC=$?
set -e
[ "$RC" = 6 ] || fail "download --overwrite of a corrupted result: exit $RC (expected 6) ($MSG)"
[ "$(sha256sum < "$WORK/dl-bad/sweeps-1-jobs-1.h5")" = "$OLD_SHA" ] ||
  fail "a download that failed its checksum replaced the file already there"
[ "$(ls -A "$WORK/dl-bad")" = sweeps-1-jobs-1.h5 ] || fail "a failed download left files: $(ls -A "$WORK/dl-bad")"
# Restored: later cases (and the restart) see the job's file as uploaded.
cat "$WORK/stored-1.h5" > "$STORED"
"$CLIENT" download "$SWEEP/jobs/1" -o "$WORK/dl-restored" > /dev/null || fail "download after restoring the stored file"
cmp -s "$WORK/dl-restored/sweeps-1-jobs-1.h5" "$WORK/dl/sweeps-1-jobs-1.h5" || fail "the restored result differs"

# 7: a file of the same name with other content is kept, and the command exits
# 7, unless --overwrite; a sweep's other files are still written.
D7=$WORK/dl-exists
mkdir -p "$D7"
printf 'not the result\n' > "$D7/sweeps-1-jobs-0.h5"
OLD_SHA=$(sha256sum < "$D7/sweeps-1-jobs-0.h5")
set +e
MSG=$("$CLIENT" download "$SWEEP/jobs/0" -o "$D7" 2>&1); RC=$?
set -e
[ "$RC" = 7 ] && echo "$MSG" | grep -q "sweeps-1-jobs-0.h5 exists with other content; not replaced (use --overwrite" ||
  fail "download over a different file: exit $RC (expected 7) ($MSG)"
[ "$(sha256sum < "$D7/sweeps-1-jobs-0.h5")" = "$OLD_SHA" ] || fail "download replaced a different file without --overwrite"
set +e
MSG=$("$CLIENT" download "$SWEEP" -o "$D7" 2>&1); RC=$?
set -e
[ "$RC" = 7 ] || fail "download of the sweep over a different file: exit $RC (expected 7) ($MSG)"
[ "$(sha256sum < "$D7/sweeps-1-jobs-0.h5")" = "$OLD_SHA" ] ||
  fail "download of the sweep replaced a different file without --overwrite"
cmp -s "$D7/sweeps-1-jobs-1.h5" "$WORK/dl/sweeps-1-jobs-1.h5" || fail "the sweep's other file was not written: $MSG"
"$CLIENT" download "$SWEEP/jobs/0" -o "$D7" --overwrite > "$WORK/dl-over.log" ||
  fail "download --overwrite: $(cat "$WORK/dl-over.log")"
cmp -s "$D7/sweeps-1-jobs-0.h5" "$WORK/dl/sweeps-1-jobs-0.h5" || fail "download --overwrite did not write the result"
jcheck "download --overwrite matches the recorded checksum" "$WORK/status.json" '
sha = subprocess.check_output(["sha256sum", sys.argv[3]]).split()[0].decode()
[job] = [j for j in d["jobs"] if j["name"] == "sweeps/1/jobs/0"]
assert job["result"]["file_sha256"] == sha, (job["result"], sha)' "$D7/sweeps-1-jobs-0.h5"
INODE=$(stat -c %i:%Y "$D7/sweeps-1-jobs-0.h5")
MSG=$("$CLIENT" download "$SWEEP/jobs/0" -o "$D7") || fail "download of identical content: $MSG"
[ "$MSG" = "$D7/sweeps-1-jobs-0.h5 unchanged" ] || fail "download of identical content: $MSG"
[ "$(stat -c %i:%Y "$D7/sweeps-1-jobs-0.h5")" = "$INODE" ] || fail "download of identical content rewrote the file"
[ "$(ls -A "$D7" | tr '\n' ' ')" = "sweeps-1-jobs-0.h5 sweeps-1-jobs-1.h5 " ] ||
  fail "download left other files: $(ls -A "$D7")"

# --- SIGTERM: the worker gives the job back and exits ----------------------
TERM_SWEEP=$("$CLIENT" submit --no-reuse --request-id term-case "$WORK/slow.toml" | awk '{print $1}')
start_worker W5 worker5.log
wait_running "$TERM_SWEEP"
sleep 0.5
kill -TERM "$W5"
wait_exit "$W5" 30 || fail "the worker did not exit after SIGTERM"
"$CLIENT" status "$TERM_SWEEP/jobs/0" | grep -q "queued" || fail "job not given back: $("$CLIENT" status "$TERM_SWEEP/jobs/0")"
"$CLIENT" cancel "$TERM_SWEEP" > /dev/null

# --- a DEM-only job: SIGTERM checkpoints it, the next worker resumes it, and
# the result equals an uninterrupted local run bit for bit; the same scene in a
# new sweep (issue 25; first in the queue) resumes from that job's checkpoint,
# to the same bits, while the first job waits for it (twins never run side by
# side) and then takes its result
cat > "$WORK/hc-scene.toml" <<'TOML'
preset = "homogeneous-cooling"
Lx = 0.003
Ly = 0.003
Lz = 0.003
phi = 0.2
Bo = 10
Lambda = 0.0061
t_end = 0.03
TOML
# checkpoint_every = 0: no periodic checkpoints, but the stop still writes one.
{ printf 'name = "hc-resume"\ncheckpoint_every = 0\n[scene]\n'; cat "$WORK/hc-scene.toml"; } > "$WORK/hc.toml"
HC=$("$CLIENT" submit --request-id hc-case "$WORK/hc.toml" | awk '{print $1}')
start_worker WH1 worker-hc1.log
wait_running "$HC"
sleep 1.5
kill -TERM "$WH1"
wait_exit "$WH1" 30 || fail "the DEM worker did not exit after SIGTERM"
"$CLIENT" status "$HC/jobs/0" > "$WORK/hc1.log"
grep -q "queued" "$WORK/hc1.log" || fail "DEM job not given back: $(cat "$WORK/hc1.log")"
grep -q "checkpoint at t = " "$WORK/hc1.log" || fail "DEM job has no checkpoint: $(cat "$WORK/hc1.log"; tail -3 "$WORK/worker-hc1.log")"
{ printf 'name = "hc-again"\npriority = 1\ncheckpoint_every = 0\n[scene]\n'; cat "$WORK/hc-scene.toml"; } > "$WORK/hc-again.toml"
HC2=$("$CLIENT" submit "$WORK/hc-again.toml" | awk '{print $1}')
start_worker WH2 worker-hc2.log --once
OMP_NUM_THREADS=1 "$BIN/wetbed-worker" run "$WORK/hc-scene.toml" --out "$WORK/hc-reference.h5" --threads 1 --quiet ||
  fail "local DEM reference run"
wait_exit "$WH2" 120 || fail "a resuming DEM worker did not finish"
"$CLIENT" status "$HC/jobs/0" > "$WORK/hc2.log"
grep -q "succeeded" "$WORK/hc2.log" || fail "resumed DEM job: $(cat "$WORK/hc2.log")"
grep -q "reused from $HC2/jobs/0" "$WORK/hc2.log" || fail "DEM job not reused from its twin: $(cat "$WORK/hc2.log")"
"$CLIENT" status "$HC2/jobs/0" > "$WORK/hc3.log"
grep -q "succeeded" "$WORK/hc3.log" && grep -q "resumed 1 time from a checkpoint" "$WORK/hc3.log" &&
  grep -q "checkpoint from $HC/jobs/0" "$WORK/hc3.log" ||
  fail "the same scene did not resume from the first job's checkpoint: $(cat "$WORK/hc3.log")"
"$CLIENT" download "$HC/jobs/0" -o "$WORK/dl-hc" > /dev/null || fail "DEM download"
"$CLIENT" download "$HC2/jobs/0" -o "$WORK/dl-hc" > /dev/null || fail "DEM download of the same scene's job"
[ "$(ls "$WORK"/dl-hc/*.h5 | wc -l)" = 2 ] || fail "DEM downloads: $(ls "$WORK/dl-hc")"
for f in "$WORK"/dl-hc/*.h5; do
  /usr/bin/python3 "$(dirname "$0")/same_result.py" "$WORK/hc-reference.h5" "$f" ||
    fail "the resumed DEM result differs from the uninterrupted run"
done

# --- a scene that passes validation but fails in the solver: FAILED with its message
printf 'name = "tiny-box"\n[scene]\npreset = "binary-collision"\nLx = 2e-4\n' > "$WORK/tiny.toml"
TINY=$("$CLIENT" submit "$WORK/tiny.toml" | awk '{print $1}')
start_worker W6 worker6.log --once
wait_exit "$W6" 60 || fail "the worker did not finish the failing job"
"$CLIENT" status "$TINY/jobs/0" > "$WORK/tiny.log"
grep -q "failed" "$WORK/tiny.log" || fail "tiny-box job: $(cat "$WORK/tiny.log")"
grep -q "interaction cut-off" "$WORK/tiny.log" || fail "failure reason lacks the solver's message: $(cat "$WORK/tiny.log")"
grep -q "attempts 1 of" "$WORK/tiny.log" || fail "a solver error was retried: $(cat "$WORK/tiny.log")"

# --- retry SWEEP --failed queues every failed job of a sweep again (no worker
# runs now, so it stays QUEUED); once cancelled, the sweep has none to retry;
# --failed with a job name is a usage error
"$CLIENT" retry "$TINY" --failed > "$WORK/retry.log" || fail "retry --failed: $(cat "$WORK/retry.log")"
grep -q "^$TINY/jobs/0 queued" "$WORK/retry.log" || fail "retry --failed did not queue the failed job: $(cat "$WORK/retry.log")"
"$CLIENT" status "$TINY/jobs/0" | grep -q "queued" || fail "the retried job is not queued: $("$CLIENT" status "$TINY/jobs/0")"
"$CLIENT" cancel "$TINY" > /dev/null || fail "cancel after retry --failed"
"$CLIENT" --json retry "$TINY" --failed > "$WORK/retry.json" || fail "retry --failed --json"
jcheck "retry --failed --json of a sweep without failed jobs" "$WORK/retry.json" '
assert d["sweep"].startswith("sweeps/") and d["jobs"] == [], d'
"$CLIENT" retry "$TINY" --failed | grep -q "no failed job to retry" || fail "retry --failed without failed jobs says nothing"
set +e
MSG=$("$CLIENT" retry "$TINY/jobs/0" --failed 2>&1); RC=$?
set -e
[ "$RC" = 2 ] && echo "$MSG" | grep -q "takes a sweep" || fail "retry JOB --failed: exit $RC (expected 2): $MSG"

# --- the server down when a job ends: the worker keeps its result and delivers it
# once the server is back (a server of its own, with leases long enough to
# outlast the outage); a --work-dir folder is the user's and stays
DLV_ADDR=127.0.0.1:$((PORT + 2))
DLV_DATA=$WORK/deliver-data
start_deliver_server() {
  "$BIN/wetbed-server" --data-dir "$DLV_DATA" --listen "$DLV_ADDR" --lease-seconds 60 >> "$WORK/deliver-server.log" 2>&1 &
  DLV_SERVER=$!
  PIDS+=("$DLV_SERVER")
  for _ in $(seq 1 100); do
    [ "$(grep -c listening "$WORK/deliver-server.log" 2>/dev/null)" -ge "$1" ] && return 0
    sleep 0.1
  done
  fail "the delivery case's server did not start: $(tail -3 "$WORK/deliver-server.log")"
}
start_deliver_server 1
DLV_TOKEN=$(cat "$DLV_DATA/client.token")
DLV=$("$CLIENT" --server "$DLV_ADDR" --token "$DLV_TOKEN" submit "$WORK/slow.toml" | awk '{print $1}')
mkdir -p "$WORK/wd"
"$BIN/wetbed-worker" serve --server "$DLV_ADDR" --token-file "$DLV_DATA/worker.token" --threads 1 --once \
  --work-dir "$WORK/wd" > "$WORK/deliver-worker.log" 2>&1 &
DLV_WORKER=$!
PIDS+=("$DLV_WORKER")
for _ in $(seq 1 100); do grep -q "running $DLV" "$WORK/deliver-worker.log" && break; sleep 0.1; done
kill -9 "$DLV_SERVER"
for _ in $(seq 1 300); do grep -q "the upload of .* failed" "$WORK/deliver-worker.log" && break; sleep 0.1; done
grep -q "the upload of .* failed" "$WORK/deliver-worker.log" ||
  fail "the worker did not retry the upload: $(tail -5 "$WORK/deliver-worker.log")"
start_deliver_server 2
wait_exit "$DLV_WORKER" 90 || fail "the worker did not deliver after the server came back: $(tail -5 "$WORK/deliver-worker.log")"
"$CLIENT" --server "$DLV_ADDR" --token "$DLV_TOKEN" status "$DLV/jobs/0" > "$WORK/deliver.log"
grep -q "succeeded" "$WORK/deliver.log" || fail "delivered job: $(cat "$WORK/deliver.log"; tail -5 "$WORK/deliver-worker.log")"
[ "$(grep -c "attempt " "$WORK/deliver.log")" = 1 ] || fail "the delivery cost a rerun: $(cat "$WORK/deliver.log")"
[ -d "$WORK/wd" ] || fail "the worker removed the --work-dir folder"
[ -z "$(ls -A "$WORK/wd")" ] || fail "the worker left files in --work-dir: $(ls -A "$WORK/wd")"

# --- the server killed and restarted: everything acknowledged is still there
kill -9 "$SERVER"
sleep 0.2
start_server
"$CLIENT" status "$SWEEP" | grep -q "2 succeeded" || fail "after restart: $("$CLIENT" status "$SWEEP")"
rm -rf "$WORK/dl2"
"$CLIENT" download "$SLOW" -o "$WORK/dl2" > /dev/null || fail "download after restart"
# (Python clients: tests/e2e/python_package.sh.)

# --- TLS: a server with a certificate; the client and a worker verify it ------
# Without openssl the case is skipped, except in CI (CI set), where
# scripts/setup.sh has installed it and its absence is a broken setup.
if ! command -v openssl > /dev/null; then
  [ -z "${CI+set}" ] || fail "openssl is missing (CI is set; scripts/setup.sh installs it): the TLS case cannot run"
  echo "e2e service: TLS case skipped (no openssl)"
else
  openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost \
    -addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout "$WORK/tls.key" -out "$WORK/tls.crt" > /dev/null 2>&1
  TLS_ADDR=127.0.0.1:$((PORT + 1))
  TLS_DATA=$WORK/tls-data
  "$BIN/wetbed-server" --data-dir "$TLS_DATA" --listen "$TLS_ADDR" --tls-cert "$WORK/tls.crt" \
    --tls-key "$WORK/tls.key" > "$WORK/tls-server.log" 2>&1 &
  PIDS+=("$!")
  for _ in $(seq 1 100); do grep -q listening "$WORK/tls-server.log" 2>/dev/null && break; sleep 0.1; done
  TLS_TOKEN=$(cat "$TLS_DATA/client.token")
  set +e
  "$CLIENT" --server "$TLS_ADDR" --token "$TLS_TOKEN" status > /dev/null 2>&1
  rc=$?
  set -e
  [ "$rc" = 5 ] || fail "a plaintext client reached the TLS server (exit $rc)"
  TLS_SWEEP=$("$CLIENT" --server "$TLS_ADDR" --token "$TLS_TOKEN" --tls-ca "$WORK/tls.crt" submit "$WORK/pairs.toml" |
    awk '{print $1}') || fail "TLS submit"
  WETBED_TLS_CA="$WORK/tls.crt" "$BIN/wetbed-worker" serve --server "$TLS_ADDR" --token-file "$TLS_DATA/worker.token" \
    --threads 1 --idle-exit 2 > "$WORK/tls-worker.log" 2>&1 || fail "TLS worker: $(tail -3 "$WORK/tls-worker.log")"
  "$CLIENT" --server "$TLS_ADDR" --token "$TLS_TOKEN" --tls-ca "$WORK/tls.crt" status "$TLS_SWEEP" | head -1 |
    grep -q succeeded || fail "the TLS worker did not finish the sweep"
fi
echo "e2e service: all cases passed"
