#!/usr/bin/env bash
# scripts/validation-report.py end to end (issue 24, docs/validation.md): a
# small validation sweep through a real server and worker, one point
# cancelled; the report must hold each succeeded run's own summary numbers
# (mean, SEM, simulated and wall time, the t = 0 slip as the homogeneous
# one), the study's value and the difference, the cancelled point as not
# run, and a plot; wet results are refused. Usage: validation_report.sh BIN_DIR
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e-validation
CLIENT="$BIN/wetbed"
SCRIPT="$(dirname "$0")/../../scripts/validation-report.py"
start_server

# The validation sweep's three points in a box of 6 x 24 x 6 cells, a few ms each.
cat > "$WORK/sweep.toml" <<'TOML'
name = "validation-small"
[scene]
preset = "fluidized"
cell_size = 4.4515e-4
Nx = 6
Ny = 24
Nz = 6
t_end = 0.004
output_every = 50
[sweep]
mode = "list"
[[sweep.points]]
phi = 0.05
[[sweep.points]]
phi = 0.10
[[sweep.points]]
phi = 0.15
TOML
SWEEP=$("$CLIENT" submit "$WORK/sweep.toml" | awk '{print $1}')
"$CLIENT" cancel "$SWEEP/jobs/2" > /dev/null || fail "cancel"
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --idle-exit 2 --work-dir "$WORK/wd" \
  > "$WORK/worker.log" 2>&1 || fail "worker: $(cat "$WORK/worker.log")"
"$CLIENT" results "$SWEEP" --format json > "$WORK/results.json"
echo "## Why they differ (hand-written)" > "$WORK/notes.md"
/usr/bin/python3 "$SCRIPT" --client "$CLIENT" --sweep "$SWEEP" -o "$WORK/out/validation.md" --notes "$WORK/notes.md" \
  > "$WORK/report.log" 2>&1 || fail "report: $(cat "$WORK/report.log")"
[ -s "$WORK/out/validation.png" ] || fail "no plot"
"$CLIENT" download "$SWEEP" -o "$WORK/dl" > /dev/null
/usr/bin/python3 - "$WORK/out/validation.md" "$WORK/dl" <<'PY' || fail "the report's numbers: $(cat "$WORK/out/validation.md")"
import glob, sys, h5py
md = open(sys.argv[1]).read()
study = {0.05: 0.94, 0.10: 0.87}
rows = {}
for line in md.splitlines():
    if line.startswith("| 0."):
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[float(cells[0])] = cells
assert set(rows) == {0.05, 0.10, 0.15}, sorted(rows)
assert "not run: sweeps/1/jobs/2 is cancelled" in rows[0.15][2], rows[0.15]
files = sorted(glob.glob(sys.argv[2] + "/*.h5"))
assert len(files) == 2, files
for path in files:
    with h5py.File(path, "r") as f:
        a = f["summary"].attrs
        phi = round(float(a["phi_actual"]), 2)
        cells = rows[phi]
        mean = float(a["slip_over_vt_mean"])
        assert cells[2].startswith(f"{mean:.4f}"), (cells, mean)
        if int(a["steady"]):
            assert f"± {float(a['slip_over_vt_sem']):.4f}" in cells[2], cells
        assert cells[3] == f"{study[phi]}", cells
        assert cells[4].startswith(f"{mean - study[phi]:+.4f}"), cells
        homog = float(f["timeseries/slip_over_vt"][0])
        assert cells[6] == f"{homog:.4f} / {dict([(0.05, 0.69), (0.10, 0.54)])[phi]}", cells
        assert cells[9] == f"{float(a['t_end_s']):.3f}", cells
        assert cells[10].startswith(f"{float(a['wall_seconds']):.0f} s"), cells
        assert f"phi {phi:g}: 0.0-0.1: " in md
assert "## Why they differ (hand-written)" in md
print("report rows checked:", sorted(rows))
PY

# Wet results are not the study's dry values: refused, naming the file.
sed -e 's/name = "validation-small"/name = "wet"/' -e 's/^t_end = 0.004/t_end = 0.002\nBo = 10\nLambda = 0.0061/' \
  -e '/\[sweep\]/,$d' "$WORK/sweep.toml" > "$WORK/wet.toml"
WET=$("$CLIENT" submit "$WORK/wet.toml" | awk '{print $1}')
"$BIN/wetbed-worker" serve --token-file "$DATA/worker.token" --threads 1 --idle-exit 2 --work-dir "$WORK/wd" \
  > "$WORK/worker-wet.log" 2>&1 || fail "worker: $(cat "$WORK/worker-wet.log")"
"$CLIENT" download "$WET" -o "$WORK/wet" > /dev/null
set +e
/usr/bin/python3 "$SCRIPT" --results "$WORK"/wet/*.h5 -o "$WORK/out/wet.md" > "$WORK/wet-report.log" 2>&1
rc=$?
set -e
[ "$rc" = 2 ] || fail "a wet result gave exit $rc: $(cat "$WORK/wet-report.log")"
grep -q "wet results given: .*sweeps-2-jobs-0.h5" "$WORK/wet-report.log" || fail "the refusal: $(cat "$WORK/wet-report.log")"
[ ! -e "$WORK/out/wet.md" ] || fail "a refused report was written"
echo "validation_report: ok"
