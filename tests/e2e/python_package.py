"""The Python package wetbed against a real wetbed-server (started by
python_package.sh) and a worker this script starts: tokens, submit, status,
watch, results (against the C++ client's), results_frame, download (checksums,
existing files, a corrupted stored file), cancel, retry, errors, TLS.

Usage: python_package.py BIN_DIR DATA_DIR ADDR WORK_DIR [TLS_ADDR TLS_CA TLS_DATA]"""
import hashlib
import json
import os
import subprocess
import sys

import grpc

import wetbed

BIN, DATA, ADDR, WORK = sys.argv[1:5]
TLS_ADDR, TLS_CA, TLS_DATA = (sys.argv[5:8] + ["", "", ""])[:3]
TOKEN_FILE = os.path.join(DATA, "client.token")
with open(TOKEN_FILE) as f:
    TOKEN = f.read().strip()


def check(condition, what):
    if not condition:
        raise SystemExit(f"python package: {what}")


def refused(code, call, *args, contains="", **kw):
    """Runs call(*args, **kw), which must raise WetbedError with code (and a
    message containing `contains`); returns the error."""
    try:
        got = call(*args, **kw)
    except wetbed.WetbedError as e:
        check(e.code == code, f"{call.__name__}{args}: {e.code} instead of {code}: {e.message}")
        check(contains in e.message, f"{call.__name__}{args}: {e.message!r} lacks {contains!r}")
        return e
    raise SystemExit(f"python package: {call.__name__}{args} gave {got!r} instead of {code}")


def write(name, text):
    path = os.path.join(WORK, name)
    with open(path, "w") as f:
        f.write(text)
    return path


def sha256_of(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def finish(watch):
    """Every update of a watch, checked: only the last is done, each differs
    from the one before, and the overall fraction never goes back."""
    updates = list(watch)
    check(updates and updates[-1]["done"], f"watch ended before the sweep: {updates[-1:]}")
    check(not any(u["done"] for u in updates[:-1]), "watch went on after a done update")
    check(all(a != b for a, b in zip(updates, updates[1:])), "watch repeated an update")
    fractions = [u["fraction"] for u in updates]
    check(fractions == sorted(fractions), f"overall fraction went back: {fractions}")
    return updates[-1]


PAIRS = 'name = "pairs"\n[scene]\npreset = "binary-collision"\n[sweep]\nnormal_speed = [0.1, 0.2]\n'
HOLD = 'name = "hold"\n[scene]\npreset = "binary-collision"\n[sweep]\nnormal_speed = [0.3, 0.4]\n'
# Passes the server's checks, fails in the solver (the box is smaller than the cut-off).
TINY = 'name = "tiny-box"\n[scene]\npreset = "binary-collision"\nLx = 2e-4\n'
BAD = 'name = "bad"\n[scene]\npreset = "binary-collision"\nmu_pp = -1\n'

# --- tokens -------------------------------------------------------------------
os.environ.pop("WETBED_TOKEN", None)
try:
    wetbed.Client(ADDR)
    raise SystemExit("python package: a Client without any token was made")
except ValueError as e:
    check("no token given" in str(e), f"no token: {e}")
refused(grpc.StatusCode.UNAUTHENTICATED, wetbed.Client(ADDR, "0" * 64).status)
with open(os.path.join(DATA, "worker.token")) as f:
    refused(grpc.StatusCode.PERMISSION_DENIED, wetbed.Client(ADDR, f.read().strip()).status)
check(wetbed.Client(ADDR, token_file=TOKEN_FILE).status() == [], "a new server has sweeps")
os.environ["WETBED_TOKEN"] = TOKEN
client = wetbed.Client(ADDR)
client.wait_ready(10)

# --- submit, and what the server refuses ----------------------------------------
pairs = client.submit(write("pairs.toml", PAIRS))
check(pairs == "sweeps/1", f"first sweep: {pairs}")
check(client.submit(os.path.join(WORK, "pairs.toml")) == pairs, "an unchanged file made a second sweep")
again = client.submit(os.path.join(WORK, "pairs.toml"), request_id="python-again")
check(again == "sweeps/2", f"a new request id: {again}")
refused(grpc.StatusCode.INVALID_ARGUMENT, client.submit, write("bad.toml", BAD), contains="mu_pp")
tiny = client.submit(write("tiny.toml", TINY))
hold = client.submit(write("hold.toml", HOLD))

sweeps = client.status()
check(sorted(s["name"] for s in sweeps) == [pairs, again, tiny, hold], f"status(): {sweeps}")
s = client.status(pairs)
check(s["display_name"] == "pairs" and s["state"] == "QUEUED" and s["job_counts"]["total"] == 2, s)
check(s["axis_keys"] == ["normal_speed"] and s["create_time"].tzinfo is not None, s)
check([j["point"] for j in s["jobs"]] == [{"normal_speed": 0.1}, {"normal_speed": 0.2}], s["jobs"])
check([j["state"] for j in s["jobs"]] == ["QUEUED", "QUEUED"], s["jobs"])
j = client.status(pairs + "/jobs/1")
check(j["name"] == pairs + "/jobs/1" and j["attempts"] == [] and 'preset = "binary-collision"' in j["scene_toml"], j)
check(j["estimate"]["particles"] == 2, j["estimate"])
refused(grpc.StatusCode.NOT_FOUND, client.status, "sweeps/99")
refused(grpc.StatusCode.NOT_FOUND, client.status, pairs + "/jobs/7", contains="has no job 7")

# --- cancel and retry before any worker runs ------------------------------------
c = client.cancel(again)
check(c["name"] == again and c["state"] == "CANCELLED" and c["job_counts"]["cancelled"] == 2, c)
j0 = client.cancel(hold + "/jobs/0")
check(j0["state"] == "CANCELLED" and j0["failure_reason"] == "cancelled by the user", j0)
refused(grpc.StatusCode.FAILED_PRECONDITION, client.cancel, hold + "/jobs/0")
check(client.retry(hold + "/jobs/0")["state"] == "QUEUED", "retry of a cancelled job")
refused(grpc.StatusCode.FAILED_PRECONDITION, client.retry, hold + "/jobs/0")
check(client.cancel(hold + "/jobs/1")["state"] == "CANCELLED", "cancel of hold/jobs/1")
check(client.retry(pairs) == [], "retry of a sweep without failed jobs")

# --- a worker runs them; watch follows -------------------------------------------
worker = subprocess.Popen(
    [os.path.join(BIN, "wetbed-worker"), "serve", "--server", ADDR, "--token-file", os.path.join(DATA, "worker.token"),
     "--threads", "1", "--idle-exit", "60"],
    stdout=open(os.path.join(WORK, "worker.log"), "w"), stderr=subprocess.STDOUT)
try:
    last = finish(client.watch(pairs, interval=0.2))
    check(last["state"] == "SUCCEEDED" and (last["total"], last["succeeded"], last["failed"]) == (2, 2, 0), last)
    check([r["fraction"] for r in last["jobs"]] == [1.0, 1.0], last)
    last = finish(client.watch(tiny, interval=0.2))
    check(last["state"] == "FAILED" and last["failed"] == 1, last)
    check("interaction cut-off" in last["jobs"][0]["failure_reason"], last)
    last = finish(client.watch(hold, interval=0.2))
    check([r["state"] for r in last["jobs"]] == ["SUCCEEDED", "CANCELLED"] and last["state"] == "CANCELLED", last)

    # retry SWEEP: its failed job runs (and fails) once more.
    queued = client.retry(tiny)
    check([q["name"] for q in queued] == [tiny + "/jobs/0"] and queued[0]["state"] == "QUEUED", queued)
    finish(client.watch(tiny, interval=0.2))
    t = client.status(tiny + "/jobs/0")
    check(t["state"] == "FAILED" and [a["outcome"] for a in t["attempts"]] == ["FAILED", "FAILED"], t["attempts"])
finally:
    worker.terminate()
    worker.wait(30)

# --- results: the C++ client's numbers ---------------------------------------------
rows = client.results(pairs)
check([r["job"] for r in rows] == [pairs + "/jobs/0", pairs + "/jobs/1"], rows)
check([r["normal_speed"] for r in rows] == [0.1, 0.2] and {r["state"] for r in rows} == {"SUCCEEDED"}, rows)
check(all(0 < r["restitution"] < 1 and r["contact_time_s"] > 0 and r["failure_reason"] == "" for r in rows), rows)
cli = json.loads(subprocess.run([os.path.join(BIN, "wetbed"), "--server", ADDR, "results", pairs, "--format", "json"],
                                check=True, capture_output=True, text=True).stdout)
check(len(cli) == 2, cli)
for ours, theirs in zip(rows, cli):
    numbers = {k: v for k, v in theirs.items() if isinstance(v, float)}
    check(len(numbers) >= 3, f"the C++ client's row has few numbers: {theirs}")
    for k, v in theirs.items():
        check(ours[k] == v, f"{ours['job']} {k}: {ours[k]!r} here, {v!r} from the C++ client")
failed_rows = client.results(tiny)
check(failed_rows[0]["state"] == "FAILED" and "interaction cut-off" in failed_rows[0]["failure_reason"], failed_rows)

try:
    import pandas  # noqa: F401
    have_pandas = True
except ImportError:
    have_pandas = False
if have_pandas:
    frame = client.results_frame(pairs)
    check(list(frame.columns) == list(rows[0]) and len(frame) == 2, frame)
    check(frame["restitution"].tolist() == [r["restitution"] for r in rows], frame)
    check(frame["job"].tolist() == [r["job"] for r in rows], frame)
else:
    try:
        client.results_frame(pairs)
        raise SystemExit("python package: results_frame without pandas gave an answer")
    except ImportError as e:
        check("python3-pandas" in str(e), str(e))
    print("e2e python: pandas is not installed; results_frame's ImportError checked")

# --- download ------------------------------------------------------------------------
folder = os.path.join(WORK, "dl")
done = client.download(pairs, folder)
check([d["status"] for d in done] == ["written", "written"], done)
for d in done:
    recorded = client.status(d["job"])["result"]["file_sha256"]
    check(d["sha256"] == recorded == sha256_of(d["path"]), f"checksums of {d}")
    check(d["bytes"] == os.path.getsize(d["path"]) and d["path"].endswith(d["job"].replace("/", "-") + ".h5"), d)
check(sorted(os.listdir(folder)) == ["sweeps-1-jobs-0.h5", "sweeps-1-jobs-1.h5"], os.listdir(folder))
check([d["status"] for d in client.download(pairs, folder)] == ["unchanged", "unchanged"], "a second download")
first = done[0]["path"]
with open(first, "ab") as f:
    f.write(b"edited")
try:
    client.download(pairs, folder)
    raise SystemExit("python package: download replaced a file with other content")
except FileExistsError as e:
    check(e.filename == first, str(e))
check(sha256_of(first) != done[0]["sha256"], "the edited file was replaced without overwrite")
check(client.download(pairs + "/jobs/0", folder, overwrite=True)[0]["status"] == "written", "overwrite")
check(sha256_of(first) == done[0]["sha256"], "overwrite did not restore the file")
refused(grpc.StatusCode.FAILED_PRECONDITION, client.download, tiny, folder, contains="nothing to download")
refused(grpc.StatusCode.FAILED_PRECONDITION, client.download, tiny + "/jobs/0", folder, contains="is FAILED")
mixed = client.download(hold, os.path.join(WORK, "dl-hold"))
check([(d["status"], d["state"]) for d in mixed] == [("written", "SUCCEEDED"), ("skipped", "CANCELLED")], mixed)
check(mixed[1]["path"] is None and mixed[1]["sha256"] is None, mixed)

# A stored file damaged on the server's disk, same size: only the checksum tells.
stored = os.path.join(DATA, "results", "1", "1.h5")
with open(stored, "r+b") as f:
    f.seek(os.path.getsize(stored) // 2)
    byte = f.read(1)
    f.seek(-1, os.SEEK_CUR)
    f.write(bytes([byte[0] ^ 0xFF]))
bad_folder = os.path.join(WORK, "dl-bad")
e = refused(grpc.StatusCode.DATA_LOSS, client.download, pairs + "/jobs/1", bad_folder,
            contains="does not match its checksum")
check(isinstance(e, wetbed.ChecksumError), repr(e))
check(os.listdir(bad_folder) == [], f"a download that failed its checksum left {os.listdir(bad_folder)}")

# --- TLS -------------------------------------------------------------------------------
if TLS_ADDR:
    with open(os.path.join(TLS_DATA, "client.token")) as f:
        tls_token = f.read().strip()
    with wetbed.Client(TLS_ADDR, tls_token, tls_ca=TLS_CA) as tls:
        check(tls.status() == [], "status over TLS")
    refused(grpc.StatusCode.UNAVAILABLE, wetbed.Client(TLS_ADDR, tls_token, timeout=10).status)
client.close()
print("e2e python: package ok (pandas: %s, TLS: %s)" % (have_pandas, bool(TLS_ADDR)))
