#!/usr/bin/env bash
# End-to-end test of the client as people use it (issue 25), against a real
# server and worker on loopback. Usage: client.sh BIN_DIR
# Cases: no token is said before any call; per-command help; watch redraws in
# place on a terminal and prints one line per change of state into a file,
# with the reasons of failed and cancelled jobs and exit 1 (failed) or 8
# (cancelled); status with state words, "1 job" and a wide Unicode sweep name
# in line; results whose columns line up, numbers in shortest form in CSV and
# JSON, an unsteady run's SEM empty, a failed job's reason, replicates
# combined (mean, standard error, count) checked against the per-job rows;
# download of a sweep without results (exit 4); plot with margins around the
# points and their error bars and the key outside the frame; bundle of a
# finished job replayed locally to the same result, of a failed one with the
# worker's log, and of a stopped one with its checkpoint, replayed from it to
# the result the job then gets.
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e-client
SRC=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$DATA"
"$BIN/wetbed-server" --data-dir "$DATA" --listen "$ADDR" --lease-seconds 3 > "$WORK/server.log" 2>&1 &
PIDS+=("$!")
for _ in $(seq 1 100); do grep -q listening "$WORK/server.log" 2>/dev/null && break; sleep 0.1; done
grep -q listening "$WORK/server.log" || fail "server did not start: $(cat "$WORK/server.log")"
export WETBED_SERVER=$ADDR
CLIENT="$BIN/wetbed"

# py CODE ARGS...: runs Python CODE (an assert fails the test) with sys.argv[1:] = ARGS.
py() { /usr/bin/python3 -c "$@"; }
# The display width of text, as a terminal shows it (East Asian wide: 2, combining: 0).
WIDTH='
import unicodedata
def width(s):
    return sum(0 if unicodedata.combining(c) else 2 if unicodedata.east_asian_width(c) in "WF" else 1 for c in s)
'

# --- no token: said before any call (this address has no server) ----------
set +e
MSG=$(env -u WETBED_TOKEN WETBED_SERVER=127.0.0.1:1 "$CLIENT" download sweeps/1 2>&1); RC=$?
set -e
[ "$RC" = 5 ] && echo "$MSG" | grep -q "no token given: pass --token TOKEN or --token-file FILE, or set WETBED_TOKEN" ||
  fail "no token: exit $RC ($MSG)"
export WETBED_TOKEN=$(cat "$DATA/client.token")

# --- per-command help -------------------------------------------------------
"$CLIENT" results --help | grep -q "^usage: wetbed results SWEEP \[--format table|csv|json\] \[--group\]" ||
  fail "results --help: $("$CLIENT" results --help)"
"$CLIENT" bundle --help | grep -q "replay.sh" || fail "bundle --help: $("$CLIENT" bundle --help)"
"$CLIENT" --help | grep -q "8 the sweep ended with cancelled jobs" || fail "--help lacks exit code 8"

# --- the sweeps ---------------------------------------------------------------
cat > "$WORK/rep.toml" <<'TOML'
name = "Düse 流動層"
[scene]
preset = "binary-collision"
[sweep]
normal_speed = [0.1, 0.3]
replicates = 3
TOML
# Too short for a steady state: slip_over_vt_sem is 0 in its summary.
cat > "$WORK/unsteady.toml" <<'TOML'
name = "unsteady"
[scene]
preset = "fluidized"
cell_size = 4.4515e-4
Nx = 4
Ny = 16
Nz = 4
t_end = 0.02
[sweep]
phi = [0.05]
TOML
printf 'name = "tiny-box"\n[scene]\npreset = "binary-collision"\nLx = 2e-4\n' > "$WORK/tiny.toml"
REP=$("$CLIENT" submit "$WORK/rep.toml" | awk '{print $1}')
UNSTEADY=$("$CLIENT" submit "$WORK/unsteady.toml" | awk '{print $1}')
TINY=$("$CLIENT" submit "$WORK/tiny.toml" | awk '{print $1}')

# --- watch on a terminal (script gives it one): the board is redrawn in place,
# the cursor moved up over the last frame (7 lines: 6 jobs and the total), the
# screen never cleared. No worker runs yet, so the sweep cannot end.
if ! command -v script > /dev/null; then
  [ -z "${CI+set}" ] || fail "script (util-linux) is missing: the terminal case of watch cannot run"
  echo "e2e client: watch on a terminal skipped (no script)"
else
  set +e
  timeout 3 script -qfec "'$CLIENT' watch $REP --interval 0.1" /dev/null > "$WORK/tty.out" 2> "$WORK/tty.err"
  set -e
  py '
import sys
out = open(sys.argv[1], "rb").read()
assert out.count(b"\r\x1b[7A\x1b[J") >= 1, out[:600]
assert b"\x1b[2J" not in out, out[:600]
assert b"sweeps/1/jobs/5 [" in out and b"overall [" in out, out[:600]' "$WORK/tty.out" ||
    fail "watch on a terminal: $(head -c 600 "$WORK/tty.out" | cat -v)"
fi

"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --idle-exit 2 > "$WORK/worker.log" 2>&1 &
WORKER=$!
PIDS+=("$WORKER")

# --- watch into a file: one line per change of state, not the board ----------
timeout 120 "$CLIENT" watch "$REP" --interval 0.1 > "$WORK/watch-rep.log" ||
  fail "watch of the replicates: $(cat "$WORK/watch-rep.log")"
py '
import sys
sweep, lines = sys.argv[2], open(sys.argv[1]).read().splitlines()
assert lines[0].startswith(sweep + ": 6 jobs: "), lines
assert lines[-1] == sweep + " ended: 6 jobs: 0 queued, 0 running, 6 succeeded, 0 failed, 0 cancelled", lines
assert not any("[" in l for l in lines), lines  # no progress bars
for k in range(6):
    states = [l.split()[1] for l in lines[1:-1] if l.split()[0] == sweep + "/jobs/" + str(k)]
    assert states and states[-1] == "succeeded", (k, lines)
    assert all(a != b for a, b in zip(states, states[1:])), (k, lines)  # a line per change only
    assert set(states) <= {"leased", "running", "succeeded"}, (k, lines)' "$WORK/watch-rep.log" "$REP" ||
  fail "watch into a file: $(cat "$WORK/watch-rep.log")"
set +e
timeout 60 "$CLIENT" watch "$TINY" --interval 0.1 > "$WORK/watch-tiny.log"; RC=$?
set -e
[ "$RC" = 1 ] || fail "watch of a failed sweep: exit $RC (expected 1): $(cat "$WORK/watch-tiny.log")"
grep -q "^$TINY/jobs/0  failed: scene error: box length Lx = 0.0002 m" "$WORK/watch-tiny.log" ||
  fail "watch does not give the failure's reason: $(cat "$WORK/watch-tiny.log")"
timeout 120 "$CLIENT" watch "$UNSTEADY" --interval 0.2 > "$WORK/watch-unsteady.log" ||
  fail "watch of the fluidized run: $(cat "$WORK/watch-unsteady.log"; tail -5 "$WORK/worker.log")"
wait_exit() { timeout "$2" bash -c "while kill -0 $1 2>/dev/null; do sleep 0.2; done"; }
wait_exit "$WORKER" 30 || fail "the worker did not exit when idle"

# --- status: words for states, "1 job", a wide Unicode name in line ------------
"$CLIENT" status > "$WORK/status.txt"
py "$WIDTH"'
import re, sys
lines = open(sys.argv[1]).read().splitlines()
assert len(lines) == 3 and any("Düse 流動層" in l for l in lines), lines
# Each column starts at one display column on every line: the state, then the counts.
for what in (r"  (succeeded|failed)  ", r"\d+ jobs?: "):
    cols = {width(l[:re.search(what, l).start()]) for l in lines}
    assert len(cols) == 1, (what, cols, lines)
assert any(re.search(r"  failed  +1 job: 0 queued", l) for l in lines), lines
assert not any(re.search("[A-Z]{4,}", l) for l in lines), lines' "$WORK/status.txt" ||
  fail "status: $(cat "$WORK/status.txt")"
"$CLIENT" status "$TINY/jobs/0" > "$WORK/status-tiny.txt"
grep -q "^$TINY/jobs/0  failed  attempts 1 of" "$WORK/status-tiny.txt" &&
  grep -q "  attempt 1: worker .*  failed  t 0 -> 0 s" "$WORK/status-tiny.txt" &&
  ! grep -q "ATTEMPT_OUTCOME_\|FAILED" "$WORK/status-tiny.txt" || fail "status JOB: $(cat "$WORK/status-tiny.txt")"

# --- results ------------------------------------------------------------------
"$CLIENT" results "$REP" > "$WORK/rep.txt"
"$CLIENT" results "$REP" --format csv > "$WORK/rep.csv"
"$CLIENT" results "$REP" --json > "$WORK/rep.json"
"$CLIENT" results "$REP" --group --json > "$WORK/rep-group.json"
"$CLIENT" results "$REP" --group --format csv > "$WORK/rep-group.csv"
py '
import csv, json, math, re, statistics, sys
table, rows, groups = open(sys.argv[1]).read(), json.load(open(sys.argv[3])), json.load(open(sys.argv[4]))
# The per-job table: every value of a column ends where its header ends
# (numbers are right-aligned), so all lines are equally long.
per_job, combined = table.split("\n\nreplicates combined")
lines = per_job.splitlines()
assert len(lines) == 7 and len({len(l) for l in lines}) == 1, lines
for m in re.finditer(r"\S+", lines[0]):
    if m.group() in ("job", "state"):
        continue
    for l in lines[1:]:
        assert l[m.end() - 1] != " " and (m.end() == len(l) or l[m.end()] == " "), (m.group(), l)
assert "jobs" in combined.splitlines()[1] and len(combined.splitlines()) == 4, combined
# CSV numbers in their shortest exact form: the text Python gives the same double.
by_job = {r["job"]: r for r in rows}
for r in csv.DictReader(open(sys.argv[2])):
    for key in ("restitution", "contact_time_s", "normal_speed"):
        value = by_job[r["job"]][key]
        assert float(r[key]) == value and len(r[key]) <= len(repr(value)), (key, r[key], value)
# The grouped view: per point the mean of the jobs and the standard error across them.
assert len(groups) == 2, groups
for g in groups:
    jobs = [by_job[j] for j in g["jobs"]]
    assert g["replicates"] == len(jobs) == 3 and all(j["normal_speed"] == g["normal_speed"] for j in jobs), g
    for key in ("restitution", "wall_seconds"):
        values = [j[key] for j in jobs]
        assert math.isclose(g[key], statistics.mean(values), rel_tol=1e-12), (key, g, values)
        se = statistics.stdev(values) / math.sqrt(len(values))
        assert math.isclose(g[key + "_se"], se, rel_tol=1e-9, abs_tol=1e-300), (key, g, values)
assert "wall_seconds_se" in open(sys.argv[5]).readline()
# JSON numbers in their shortest round-trip form too: every real in the
# text reads back as itself and is no longer than Python'"'"'s shortest repr.
reals = 0
for path in (sys.argv[3], sys.argv[4]):
    for tok in re.findall(r"(?<![\w./-])-?\d+(?:\.\d+(?:[eE][-+]?\d+)?|[eE][-+]?\d+)", open(path).read()):
        x = float(tok)
        assert float(repr(x)) == x and len(tok) <= len(repr(x)), (path, tok, repr(x))
        reals += 1
assert reals > 10, reals' \
  "$WORK/rep.txt" "$WORK/rep.csv" "$WORK/rep.json" "$WORK/rep-group.json" "$WORK/rep-group.csv" ||
  fail "results of the replicates: $(cat "$WORK/rep.txt" "$WORK/rep-group.json")"

# An unsteady run: its summary has slip_over_vt_sem = 0, which is no error.
"$CLIENT" results "$UNSTEADY" --format csv > "$WORK/unsteady.csv"
"$CLIENT" results "$UNSTEADY" --json > "$WORK/unsteady.json"
"$CLIENT" results "$UNSTEADY" > "$WORK/unsteady.txt"
py '
import csv, json, sys
[r] = list(csv.DictReader(open(sys.argv[1])))
assert r["steady"] == "0", "the fluidized run found a steady state: make t_end shorter (%s)" % r
assert r["slip_over_vt_sem"] == "" and float(r["slip_over_vt_std"]) > 0, r
[j] = json.load(open(sys.argv[2]))
assert j["slip_over_vt_sem"] is None and j["steady"] == 0, j
head, row = open(sys.argv[3]).read().splitlines()
at = head.index("slip_over_vt_sem")
assert row[at:at + len("slip_over_vt_sem")].strip() == "", (head, row)' \
  "$WORK/unsteady.csv" "$WORK/unsteady.json" "$WORK/unsteady.txt" ||
  fail "results of an unsteady run: $(cat "$WORK/unsteady.csv" "$WORK/unsteady.txt")"

# A failed job: its reason in the table, the CSV and the JSON.
"$CLIENT" results "$TINY" | grep -q "^$TINY/jobs/0  failed: scene error: box length" ||
  fail "results table lacks the failure: $("$CLIENT" results "$TINY")"
"$CLIENT" results "$TINY" --format csv > "$WORK/tiny.csv"
"$CLIENT" results "$TINY" --json > "$WORK/tiny.json"
py '
import csv, json, sys
[r] = list(csv.DictReader(open(sys.argv[1])))
assert r["state"] == "FAILED" and r["failure_reason"].startswith("scene error: box length"), r
[j] = json.load(open(sys.argv[2]))
assert j["failure_reason"] == r["failure_reason"], (j, r)' "$WORK/tiny.csv" "$WORK/tiny.json" ||
  fail "results of a failed job: $(cat "$WORK/tiny.csv" "$WORK/tiny.json")"

# --- download of a sweep with nothing to download: exit 4, no folder -----------
set +e
MSG=$("$CLIENT" download "$TINY" -o "$WORK/dl-none" 2>&1); RC=$?
set -e
[ "$RC" = 4 ] && echo "$MSG" | grep -q "$TINY has no result to download" ||
  fail "download of a sweep without results: exit $RC ($MSG)"
[ ! -e "$WORK/dl-none" ] || fail "a download without results made its folder"

# --- a cancelled sweep: watch gives the reason and exits 8 ---------------------
CANC=$("$CLIENT" submit --request-id cancelled "$WORK/tiny.toml" | awk '{print $1}')
"$CLIENT" cancel "$CANC" > /dev/null
set +e
timeout 30 "$CLIENT" watch "$CANC" > "$WORK/watch-cancel.log"; RC=$?
set -e
[ "$RC" = 8 ] && grep -q "^$CANC/jobs/0  cancelled: ." "$WORK/watch-cancel.log" ||
  fail "watch of a cancelled sweep: exit $RC (expected 8): $(cat "$WORK/watch-cancel.log")"

# --- plot: a margin around the points and their error bars, the key outside ---
# gnuplot replays the saved script: GPVAL_* are the axis ranges drawn; a
# text rendering shows where the key went.
gp_check() {
  gnuplot -e "load '$1'; set print '$1.range'; print GPVAL_X_MIN, GPVAL_X_MAX, GPVAL_Y_MIN, GPVAL_Y_MAX; \
set terminal dumb size 100,30; set output '$1.txt'; replot" 2> /dev/null
  py '
import re, sys
x0, x1, y0, y1 = map(float, open(sys.argv[1] + ".range").read().split())
points = [list(map(float, l.split())) for l in open(sys.argv[1]).read().split("<< EOD\n")[1].split("EOD")[0].splitlines()]
dx, dy = (x1 - x0) * 0.02, (y1 - y0) * 0.02
for x, y, e in points:
    assert x0 + dx < x < x1 - dx and y0 + dy < y - e and y + e < y1 - dy, (x, y, e, x0, x1, y0, y1)
art = open(sys.argv[1] + ".txt").read().splitlines()
frame = [i for i, l in enumerate(art) if re.search(r"\+-{20,}\+", l)]  # the top and bottom of the frame
key = [i for i, l in enumerate(art) if "(error bars:" in l]
assert len(frame) == 2 and key and key[0] > frame[1], (frame, key, "\n".join(art))' "$1"
}
"$CLIENT" plot "$REP" --x normal_speed --y restitution -o "$WORK/rep.png" --script "$WORK/rep.gp" > /dev/null ||
  fail "plot of the replicates"
[ "$(head -c 4 "$WORK/rep.png" | od -An -c | tr -d ' ')" = "211PNG" ] || fail "plot is not a PNG"
gp_check "$WORK/rep.gp" || fail "plot of the replicates: $(cat "$WORK/rep.gp")"
"$CLIENT" plot "$UNSTEADY" --x phi --y slip_over_vt_mean -o "$WORK/slip.png" --script "$WORK/slip.gp" > /dev/null 2>&1 ||
  fail "plot with error bars"
grep -q "^0.05 [0-9.e-]* [0-9.e-]*[1-9][0-9.e-]*$" "$WORK/slip.gp" || fail "the plot has no error bar: $(cat "$WORK/slip.gp")"
gp_check "$WORK/slip.gp" || fail "plot with error bars: $(cat "$WORK/slip.gp")"

# --- bundle: a finished job, replayed locally to the same result; a failed one -
"$CLIENT" bundle "$REP/jobs/1" -o "$WORK/bundle" > "$WORK/bundle.log" || fail "bundle: $(cat "$WORK/bundle.log")"
"$CLIENT" --json status "$REP/jobs/1" > "$WORK/job1.json"
py '
import json, os, sys, hashlib
b, job = sys.argv[1], json.load(open(sys.argv[2]))
assert sorted(os.listdir(b)) == ["README.md", "job.json", "replay.sh", "result.h5", "scene.toml", "sweep.toml"], os.listdir(b)
assert open(b + "/scene.toml").read() == job["scene_toml"]
bundled = json.load(open(b + "/job.json"))
assert bundled["name"] == job["name"] and bundled["scene_hash"] == job["scene_hash"], bundled
assert [a["worker_id"] for a in bundled["attempts"]] == [a["worker_id"] for a in job["attempts"]], bundled
assert hashlib.sha256(open(b + "/result.h5", "rb").read()).hexdigest() == job["result"]["file_sha256"]
readme = open(b + "/README.md").read()
for text in ("state: succeeded", job["scene_hash"], "| 1 | succeeded | " + job["attempts"][0]["worker_id"], "Workers\x27 logs"):
    assert text in readme, (text, readme)
assert os.access(b + "/replay.sh", os.X_OK)
assert sum(l.count("wetbed-worker") and " run scene.toml" in l for l in open(b + "/replay.sh") if not l.startswith("#")) == 1' \
  "$WORK/bundle" "$WORK/job1.json" || fail "bundle of a finished job: $(ls -la "$WORK/bundle"; cat "$WORK/bundle/README.md")"
(cd / && WETBED_WORKER="$BIN/wetbed-worker" "$WORK/bundle/replay.sh" --threads 1 --quiet) || fail "the bundle's replay failed"
/usr/bin/python3 "$SRC/tests/e2e/same_result.py" "$WORK/bundle/result.h5" "$WORK/bundle/replay.h5" ||
  fail "the replay differs from the job's result"
set +e
MSG=$("$CLIENT" bundle "$REP/jobs/1" -o "$WORK/bundle" 2>&1); RC=$?
set -e
[ "$RC" = 7 ] && echo "$MSG" | grep -q "is not empty" || fail "bundle into a full folder: exit $RC ($MSG)"
set +e
MSG=$("$CLIENT" bundle "$REP" -o "$WORK/bundle-sweep" 2>&1); RC=$?
set -e
[ "$RC" = 2 ] && echo "$MSG" | grep -q "is not a job name" || fail "bundle of a sweep: exit $RC ($MSG)"
"$CLIENT" bundle "$TINY/jobs/0" -o "$WORK/bundle-failed" > /dev/null || fail "bundle of a failed job"
[ ! -e "$WORK/bundle-failed/result.h5" ] || fail "a failed job's bundle has a result"
grep -q "^- reason: scene error: box length" "$WORK/bundle-failed/README.md" &&
  grep -q "| 1 | failed | .* | scene error: box length" "$WORK/bundle-failed/README.md" ||
  fail "the failed job's bundle: $(cat "$WORK/bundle-failed/README.md")"
set +e
WETBED_WORKER="$BIN/wetbed-worker" "$WORK/bundle-failed/replay.sh" > "$WORK/replay-failed.log" 2>&1; RC=$?
set -e
[ "$RC" = 3 ] && grep -q "scene error: box length" "$WORK/replay-failed.log" ||
  fail "the failed job's replay: exit $RC (expected 3, the scene error): $(cat "$WORK/replay-failed.log")"
# The worker sent the end of its log with the failure: the bundle has it.
grep -q "^wetbed-worker: running $TINY/jobs/0 (attempt 1)" "$WORK/bundle-failed/attempt-1.log" &&
  grep -q "| 1 | failed | .* | scene error: box length.* | \`attempt-1.log\` |" "$WORK/bundle-failed/README.md" ||
  fail "the failed job's bundle lacks the worker's log: $(ls "$WORK/bundle-failed"; cat "$WORK/bundle-failed/README.md")"

# --- bundle of a stopped job: its checkpoint, the worker's log, a replay that
# resumes from the checkpoint and ends where the job ends once a worker
# finishes it (the run takes seconds; SIGTERM comes as it starts).
printf 'name = "stopped"\ncheckpoint_every = 0\n[scene]\npreset = "fluidized"\ncell_size = 4.4515e-4\nNx = 4\nNy = 16\nNz = 4\nt_end = 0.3\n' \
  > "$WORK/stopped.toml"
STOPPED=$("$CLIENT" submit "$WORK/stopped.toml" | awk '{print $1}')/jobs/0
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once > "$WORK/worker-stop.log" 2>&1 &
WORKER=$!
PIDS+=("$WORKER")
for _ in $(seq 1 300); do grep -q "running $STOPPED" "$WORK/worker-stop.log" && break; sleep 0.1; done
kill -TERM "$WORKER"
wait_exit "$WORKER" 60 || fail "the worker did not stop on SIGTERM"
grep -q "checkpoint of $STOPPED at t = .* uploaded" "$WORK/worker-stop.log" ||
  fail "the stopped job uploaded no checkpoint: $(cat "$WORK/worker-stop.log")"
"$CLIENT" --json status "$STOPPED" > "$WORK/stopped.json"
"$CLIENT" bundle "$STOPPED" -o "$WORK/bundle-stopped" > /dev/null || fail "bundle of a stopped job"
py '
import glob, hashlib, json, os, sys
b, job, data, name = sys.argv[1], json.load(open(sys.argv[2])), sys.argv[3], sys.argv[4]
assert job["state"] == "QUEUED" and job["checkpoint_simulated_time_s"] > 0, job
assert sorted(os.listdir(b)) == ["README.md", "attempt-1.log", "checkpoint.h5", "job.json", "replay.sh", "scene.toml", "sweep.toml"], os.listdir(b)
digest = lambda p: hashlib.sha256(open(p, "rb").read()).hexdigest()
_, sweep, _, index = name.split("/")
[held] = glob.glob(data + "/checkpoints/" + sweep + "/" + index + "-*.h5")  # the one the server holds for it
assert digest(b + "/checkpoint.h5") == digest(held) and os.path.getsize(held) == job["checkpoint_size_bytes"]
log = open(b + "/attempt-1.log").read()
assert log.startswith("wetbed-worker: running " + name + " (attempt 1)"), log
assert "checkpoint of " + name + " at t = " in log, log
assert json.load(open(b + "/job.json"))["attempts"][0]["log_tail_bytes"] == len(log.encode())
readme = open(b + "/README.md").read()
assert "| 1 | released | " in readme and "`attempt-1.log` |" in readme, readme
assert "`checkpoint.h5`: the job\x27s latest checkpoint, at t = " in readme and "`replay.sh` resumes from it" in readme, readme
[run] = [l for l in open(b + "/replay.sh") if not l.startswith("#")]
assert "run scene.toml --out replay.h5 --restart checkpoint.h5" in run, run' \
  "$WORK/bundle-stopped" "$WORK/stopped.json" "$DATA" "$STOPPED" ||
  fail "bundle of a stopped job: $(ls -la "$WORK/bundle-stopped"; cat "$WORK/bundle-stopped/README.md")"
(cd / && WETBED_WORKER="$BIN/wetbed-worker" "$WORK/bundle-stopped/replay.sh" --threads 1 --quiet) ||
  fail "the stopped job's replay failed"
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once > "$WORK/worker-finish.log" 2>&1 ||
  fail "the worker that finishes the stopped job: $(cat "$WORK/worker-finish.log")"
"$CLIENT" download "$STOPPED" -o "$WORK/dl-stopped" > /dev/null || fail "download of the finished job"
/usr/bin/python3 "$SRC/tests/e2e/same_result.py" "$WORK/dl-stopped/$(echo "$STOPPED" | tr / -).h5" \
  "$WORK/bundle-stopped/replay.h5" || fail "the replay from the checkpoint differs from the job's result"
echo "e2e client: all cases passed"
