#!/usr/bin/env bash
# A sweep's start_from end to end (issue 24, docs/model.md "Branching a run"),
# with real processes on loopback. Usage: branch.sh BIN_DIR
#   1. a job runs, uploads a checkpoint and is stopped (SIGTERM: it is given
#      back with its checkpoint);
#   2. a sweep naming it in start_from with a physical key changed is
#      refused, naming the key; one with a new dt_g is accepted;
#   3. a worker leases the branch, downloads the named job's checkpoint,
#      branches from it and completes; the result's /summary records
#      branched_from = that job, the changed key and the branched scene_hash;
#   4. a worker finishes the base job, which keeps its latest checkpoint; a
#      sweep branching from the succeeded job runs from that checkpoint;
#   5. a sweep of 2 replicates from that checkpoint: the same seed, distinct
#      branch_seeds (status shows it), replicate 1 kicked, different /final.
# Waits are bounded polls for events, not timing thresholds.
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e-branch
CLIENT="$BIN/wetbed"
start_server
wait_log() {
  for _ in $(seq 1 $(($3 * 10))); do
    grep -q "$2" "$1" 2>/dev/null && return 0
    sleep 0.1
  done
  return 1
}

# A small fluidized bed (2,380 particles), checkpointed every 0.6 s of wall time.
SCENE='preset = "fluidized"
cell_size = 4.4515e-4
Nx = 6
Ny = 24
Nz = 6
phi = 0.05
t_end = 0.05
output_every = 100'
printf 'name = "base"\ncheckpoint_every = 0.01\n[scene]\n%s\n' "$SCENE" > "$WORK/base.toml"
# Branches of the finished base job go on past its end, which its last
# checkpoint holds (workers write one at the end of every run).
LATER=${SCENE/t_end = 0.05/t_end = 0.06}
BASE=$("$CLIENT" submit "$WORK/base.toml" | awk '{print $1}')/jobs/0
[ "$BASE" = "sweeps/1/jobs/0" ] || fail "unexpected job $BASE"

# --- 1. the base job's checkpoint ---------------------------------------------
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd1" \
  > "$WORK/worker1.log" 2>&1 &
W1=$!
PIDS+=("$W1")
wait_log "$WORK/worker1.log" "checkpoint of $BASE at t = .* uploaded" 60 ||
  fail "no checkpoint of $BASE was uploaded: $(cat "$WORK/worker1.log")"
kill -TERM "$W1"
timeout 60 bash -c "while kill -0 $W1 2>/dev/null; do sleep 0.2; done" || fail "the worker did not stop"
"$CLIENT" status "$BASE" > "$WORK/base-status.txt"
grep -q queued "$WORK/base-status.txt" || fail "the stopped job is not queued: $(cat "$WORK/base-status.txt")"

# --- 2. refused and accepted branches ------------------------------------------
printf 'name = "wet"\nstart_from = "%s"\n[scene]\n%s\nBo = 10\nLambda = 0.0061\n' "$BASE" "$SCENE" > "$WORK/wet.toml"
if "$CLIENT" submit "$WORK/wet.toml" > "$WORK/wet.log" 2>&1; then fail "a branch with another Bo was accepted"; fi
grep -q "'Bo' = 10 here, 0 in the checkpoint" "$WORK/wet.log" || fail "the refusal does not name Bo: $(cat "$WORK/wet.log")"
printf 'name = "coarse-step"\npriority = 10\nstart_from = "%s"\n[scene]\n%s\ndt_g = 2e-5\n' "$BASE" "$SCENE" \
  > "$WORK/branch.toml"
BRANCH=$("$CLIENT" submit "$WORK/branch.toml" | awk '{print $1}')/jobs/0
[ "$BRANCH" = "sweeps/2/jobs/0" ] || fail "unexpected branch job $BRANCH"

# --- 3. the branch runs from the base job's checkpoint -------------------------
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd2" \
  > "$WORK/worker2.log" 2>&1 || fail "the worker failed: $(cat "$WORK/worker2.log")"
grep -q "running $BRANCH" "$WORK/worker2.log" || fail "the worker ran another job: $(cat "$WORK/worker2.log")"
grep -q "$BRANCH branches from $BASE's checkpoint: dt_g 1e-05 -> 2e-05" "$WORK/worker2.log" ||
  fail "the worker did not branch: $(cat "$WORK/worker2.log")"
"$CLIENT" status "$BRANCH" > "$WORK/branch-status.txt"
grep -q succeeded "$WORK/branch-status.txt" || fail "the branch did not succeed: $(cat "$WORK/branch-status.txt")"
grep -q "branches from $BASE's checkpoint (start_from)" "$WORK/branch-status.txt" ||
  fail "status does not say where the branch starts: $(cat "$WORK/branch-status.txt")"
"$CLIENT" --json status "$BRANCH" > "$WORK/branch-status.json"
"$CLIENT" --json status "$BASE" > "$WORK/base-status.json"
"$CLIENT" download "$BRANCH" -o "$WORK/dl" > "$WORK/dl.log" || fail "download: $(cat "$WORK/dl.log")"
RESULT=$(ls "$WORK"/dl/*.h5 | head -1)
/usr/bin/python3 - "$RESULT" "$WORK/branch-status.json" "$WORK/base-status.json" "$BASE" <<'PY' || fail "the branch's result"
import json, sys, h5py
f = h5py.File(sys.argv[1], "r")
s = f["summary"].attrs
text = lambda k: s[k].decode() if isinstance(s[k], bytes) else str(s[k])
branch = json.load(open(sys.argv[2]))
base = json.load(open(sys.argv[3]))
find = lambda d, k: d[k] if k in d else d["job"][k]
assert text("branched_from") == sys.argv[4], text("branched_from")
assert text("branched_keys") == "dt_g 1e-05 -> 2e-05", text("branched_keys")
assert text("branched_from_scene_hash") == find(base, "scene_hash"), (text("branched_from_scene_hash"), base)
assert text("scene_hash") == find(branch, "scene_hash") != find(base, "scene_hash"), (text("scene_hash"), branch)
t0 = float(s["branched_from_time_s"])
assert 0 < t0 < 0.05 and abs(float(s["t_end_s"]) - 0.05) < 2e-5, (t0, s["t_end_s"])
time = f["timeseries/time"][:]
assert (time[1:] > time[:-1]).all() and time[0] == 0, time
PY

# --- 4. a branch of the succeeded base job ---------------------------------------
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd3" \
  > "$WORK/worker3.log" 2>&1 || fail "the worker failed: $(cat "$WORK/worker3.log")"
grep -q "running $BASE" "$WORK/worker3.log" || fail "the worker ran another job: $(cat "$WORK/worker3.log")"
"$CLIENT" --json status "$BASE" > "$WORK/base-done.json"
# reuse = false: the branch runs here, whatever results other sweeps hold.
printf 'name = "from-done"\nreuse = false\nstart_from = "%s"\n[scene]\n%s\ndt_g = 2e-5\n' "$BASE" "$LATER" \
  > "$WORK/from-done.toml"
"$CLIENT" submit "$WORK/from-done.toml" > "$WORK/from-done.log" 2>&1 ||
  fail "a branch of the succeeded job was refused: $(cat "$WORK/from-done.log")"
FROM_DONE=$(awk '{print $1}' "$WORK/from-done.log")/jobs/0
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd4" \
  > "$WORK/worker4.log" 2>&1 || fail "the worker failed: $(cat "$WORK/worker4.log")"
grep -q "$FROM_DONE branches from $BASE's checkpoint: dt_g 1e-05 -> 2e-05" "$WORK/worker4.log" ||
  fail "the worker did not branch from the succeeded job: $(cat "$WORK/worker4.log")"
"$CLIENT" download "$FROM_DONE" -o "$WORK/dl-done" > /dev/null || fail "download of the branch of the succeeded job"
/usr/bin/python3 - "$WORK/dl-done/$(echo "$FROM_DONE" | tr / -).h5" "$WORK/base-done.json" "$BASE" <<'PY' ||
import json, sys, h5py
s = h5py.File(sys.argv[1], "r")["summary"].attrs
text = lambda k: s[k].decode() if isinstance(s[k], bytes) else str(s[k])
base = json.load(open(sys.argv[2]))
assert base["state"] == "SUCCEEDED" and abs(base["checkpoint_simulated_time_s"] - 0.05) < 2e-5, base  # its end state
assert text("branched_from") == sys.argv[3], text("branched_from")
assert float(s["branched_from_time_s"]) == base["checkpoint_simulated_time_s"], (s["branched_from_time_s"], base)
assert abs(float(s["t_end_s"]) - 0.06) < 2e-5, s["t_end_s"]
PY
  fail "the branch of the succeeded job: $(cat "$WORK/base-done.json")"

# --- 5. replicates of a branch: one checkpoint, one seed, distinct branch_seeds --
printf 'name = "replicas"\nreuse = false\nstart_from = "%s"\n[scene]\n%s\ndt_g = 2e-5\n[sweep]\nreplicates = 2\n' \
  "$BASE" "$LATER" > "$WORK/replicas.toml"
"$CLIENT" submit "$WORK/replicas.toml" > "$WORK/replicas.log" 2>&1 ||
  fail "replicates of a branch were refused: $(cat "$WORK/replicas.log")"
REPLICAS=$(awk '{print $1}' "$WORK/replicas.log")
for k in 0 1; do
  "$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --once --work-dir "$WORK/wd-r$k" \
    > "$WORK/worker-r$k.log" 2>&1 || fail "the worker failed: $(cat "$WORK/worker-r$k.log")"
done
"$CLIENT" status "$REPLICAS/jobs/1" > "$WORK/replica1-status.txt"
grep -q "branch_seed = " "$WORK/replica1-status.txt" || fail "status does not show branch_seed: $(cat "$WORK/replica1-status.txt")"
"$CLIENT" --json status "$REPLICAS/jobs/0" > "$WORK/replica0.json"
"$CLIENT" --json status "$REPLICAS/jobs/1" > "$WORK/replica1.json"
"$CLIENT" download "$REPLICAS" -o "$WORK/dl-replicas" > /dev/null || fail "download of the replicates"
/usr/bin/python3 - "$WORK/dl-replicas" "$REPLICAS" "$WORK/replica0.json" "$WORK/replica1.json" "$BASE" <<'PY' ||
import json, sys, h5py, numpy
d, name = sys.argv[1], sys.argv[2].replace("/", "-")
f = [h5py.File(f"{d}/{name}-jobs-{k}.h5", "r") for k in (0, 1)]
js = [json.load(open(p)) for p in sys.argv[3:5]]
job = lambda j: j["job"] if "job" in j else j
s = [x["summary"].attrs for x in f]
text = lambda a, k: a[k].decode() if isinstance(a[k], bytes) else str(a[k])
for k in (0, 1):
    assert job(js[k])["state"] == "SUCCEEDED", js[k]
    assert text(s[k], "branched_from") == sys.argv[5], text(s[k], "branched_from")
    assert "seed = 1\n" in text(s[k], "scene_toml"), "the replicates share the seed"
seed1 = int(job(js[1])["point"]["branch_seed"])
assert "branch_seed" not in s[0], "replicate 0 is the plain branch (branch_seed 0)"
assert seed1 != 0 and int(s[1]["branch_seed"]) == seed1, (seed1, dict(s[1]))
assert float(s[1]["branch_kick_time_s"]) == float(s[0]["branched_from_time_s"]) > 0
assert not numpy.array_equal(f[0]["final/position"][:], f[1]["final/position"][:]), "the replicates are identical"
PY
  fail "the replicates of a branch: $(cat "$WORK/replica1.json")"
echo "e2e branch: ok"
