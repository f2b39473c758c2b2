#!/usr/bin/python3
"""Turn a finished validation sweep into docs/validation.md and its plot.

The sweep is examples/validation-sweep.toml (the default dry scene at phi 0.05,
0.10 and 0.15, each stopped by sem_tol once steady and not drifting). The
report compares each run's steady slip / v_t with the value Girardi, Radl &
Sundaresan (2016) published for the same box and Table 1 values, and the
homogeneous-suspension slip (the gas's slip at t = 0, where wetbed starts it)
with theirs. docs/validation.md says how to regenerate it.

    scripts/validation-report.py --sweep sweeps/N [-o docs/validation.md]
    scripts/validation-report.py --results a.h5 b.h5 ... [-o FILE]

--sweep asks the server (WETBED_SERVER, WETBED_TOKEN, as the `wetbed` client)
for the sweep's jobs and downloads their result files; --results reads result
files already on disk. Runs /usr/bin/python3 (Debian's h5py and numpy) and
gnuplot for the plot. A hand-written explanation of the differences, if the
file given by --notes exists (default: docs/validation-notes.md), is copied in.
"""
import argparse
import datetime
import json
import math
import os
import subprocess
import sys
import tempfile
import tomllib

import h5py
import numpy as np

# Girardi, Radl & Sundaresan 2016, Powder Technology: steady dry slip / v_t in
# the default box with Table 1 values, and a homogeneous suspension's.
STUDY = {0.05: (0.94, 0.69), 0.10: (0.87, 0.54), 0.15: (0.78, 0.42)}
BIN_S = 0.1  # width of the bin means that show whether a run still drifts


def die(msg):
    print("validation-report: " + msg, file=sys.stderr)
    sys.exit(2)


def text(v):
    return v.decode() if isinstance(v, bytes) else str(v)


def read_result(path):
    """The numbers the report needs from one result file."""
    with h5py.File(path, "r") as f:
        if "summary" not in f or "timeseries" not in f:
            die(f"{path}: not a fluidized result file (no /summary or /timeseries)")
        a = {k: v for k, v in f["summary"].attrs.items()}
        scene = tomllib.loads(text(a["scene_toml"]))
        if scene.get("preset") != "fluidized":
            die(f"{path}: preset {scene.get('preset')!r}, the validation needs fluidized runs")
        num = lambda k, d=math.nan: float(a[k]) if k in a else d
        t = np.asarray(f["timeseries/time"][:], dtype=float)
        s = np.asarray(f["timeseries/slip_over_vt"][:], dtype=float)
    bins = []
    if len(t):
        edge = 0.0
        while edge < t[-1] - 1e-12:
            m = (t >= edge) & (t < edge + BIN_S)
            if m.any():
                bins.append((edge, float(s[m].mean())))
            edge += BIN_S
    return {
        "path": path,
        "phi": float(scene.get("phi", 0.05)),
        "wet": float(scene.get("Bo", 0.0)) > 0.0,
        "particles": int(num("particles", 0)),
        "mean": num("slip_over_vt_mean"),
        "sem": num("slip_over_vt_sem"),
        "steady": int(num("steady", 0)),
        "steady_start": num("steady_start_s"),
        "slope": num("slip_over_vt_slope"),
        "slope_sem": num("slip_over_vt_slope_sem"),
        "drifting": int(num("slip_drifting", 0)),
        "t_end": num("t_end_s"),
        "wall": num("wall_seconds"),
        "threads": int(num("threads", 0)),
        "stop": text(a["stop_reason"]) if "stop_reason" in a else "?",
        "homogeneous": float(s[0]) if len(s) else math.nan,
        "version": text(a.get("solver_version", b"?")),
        "build": text(a.get("solver_build", b"?")),
        "bins": bins,
    }


def study_for(phi):
    for p, v in STUDY.items():
        if abs(p - phi) < 1e-9:
            return v
    return None


def wetbed(client, *args):
    r = subprocess.run([client, *args], capture_output=True, text=True)
    if r.returncode != 0:
        die(f"`wetbed {' '.join(args)}` exited {r.returncode}: {r.stderr.strip()}")
    return r.stdout


def from_sweep(client, sweep, work):
    jobs = json.loads(wetbed(client, "results", sweep, "--format", "json"))
    done = [j for j in jobs if j.get("state") == "SUCCEEDED"]
    if done:
        wetbed(client, "download", sweep, "-o", work)
    results, missing = [], []
    for j in jobs:
        if j.get("state") == "SUCCEEDED":
            name = j["job"].replace("/", "-") + ".h5"
            results.append(read_result(os.path.join(work, name)))
        else:
            missing.append((float(j.get("phi", math.nan)), j["job"], j.get("state", "?").lower(),
                            j.get("failure_reason", "")))
    return results, missing


def f4(x):
    return "" if not math.isfinite(x) else f"{x:.4f}"


def slope_text(r):
    if not (r["steady"] and math.isfinite(r["slope"]) and math.isfinite(r["slope_sem"])):
        return "n/a"
    return f"{r['slope']:+.3f} ± {r['slope_sem']:.3f}" + (" (drifting)" if r["drifting"] else "")


def duration(s):
    if not math.isfinite(s):
        return ""
    return f"{s:.0f} s ({s / 60:.1f} min)"


def write_plot(path, rows):
    """Slip / v_t against phi: ours with 2-SEM bars, the study's, both homogeneous slips."""
    with tempfile.TemporaryDirectory() as d:
        ours = os.path.join(d, "ours.dat")
        study = os.path.join(d, "study.dat")
        with open(ours, "w") as f:
            for r in rows:
                f.write(f"{r['phi']} {r['mean']} {2 * r['sem'] if r['steady'] else 0} {r['homogeneous']}\n")
        with open(study, "w") as f:
            for p, (slip, homog) in sorted(STUDY.items()):
                f.write(f"{p} {slip} {homog}\n")
        ys = [v for r in rows for v in (r["mean"], r["homogeneous"])] + [v for s in STUDY.values() for v in s]
        lo, hi = min(ys), max(ys)
        pad = 0.08 * (hi - lo if hi > lo else 1.0)
        gp = f"""set terminal pngcairo size 900,600 font ',11'
set output '{path}'
set xlabel 'solids fraction phi'
set ylabel 'steady slip / v_t'
set xrange [0.03:0.17]
set yrange [{lo - pad}:{hi + pad}]
set key outside below horizontal
set grid
plot '{study}' using 1:2 with linespoints pt 7 ps 1.5 lc rgb '#d62728' title 'study (Girardi et al. 2016)', \\
     '{ours}' using 1:2:3 with yerrorbars pt 5 ps 1.3 lc rgb '#1f77b4' title 'wetbed (bars: 2 SEM)', \\
     '{study}' using 1:3 with lines dt 2 lc rgb '#d62728' title 'homogeneous suspension (study)', \\
     '{ours}' using 1:4 with points pt 4 ps 1.3 lc rgb '#1f77b4' title 'homogeneous suspension (wetbed, t = 0)'
"""
        r = subprocess.run(["gnuplot"], input=gp, text=True, capture_output=True)
        if r.returncode != 0:
            die("gnuplot failed: " + r.stderr.strip())


def report(rows, missing, command, notes):
    rows = sorted(rows, key=lambda r: r["phi"])
    out = ["# Validation against the study's dry slips", ""]
    out.append(f"Generated by `{command}` ({datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC); "
               "do not edit by hand: rerun it (the commands are at the end).")
    out.append("")
    versions = sorted({f"{r['version']} ({r['build']})" for r in rows})
    out.append("The default fluidized scene (box 0.008 x 0.032 x 0.008 m, 18 x 72 x 18 cells, Table 1 values, "
               "dry) at each solids fraction, run from rest until `sem_tol = 0.01` stops it once its steady "
               "window is not drifting (no earlier than `sem_min_time = 0.5` s, `t_end = 3` s at the latest: "
               "examples/validation-sweep.toml). Study: Girardi, Radl & Sundaresan (2016), Powder Technology, "
               "the same box and values. Solver: " + ", ".join(versions) + ".")
    out.append("")
    out.append("| phi | particles | wetbed slip / v_t ± SEM | study | wetbed − study ± SEM | (wetbed − study) / SEM "
               "| homogeneous: wetbed / study | steady from s | slope 1/s ± SE | simulated s | wall time | threads "
               "| stop |")
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        st = study_for(r["phi"])
        diff = r["mean"] - st[0] if st else math.nan
        z = diff / r["sem"] if st and r["steady"] and r["sem"] > 0 else math.nan
        out.append(
            f"| {r['phi']:g} | {r['particles']:,} | {f4(r['mean'])} ± {f4(r['sem']) if r['steady'] else 'n/a'}"
            f"{'' if r['steady'] else ' (not steady)'} | {st[0] if st else 'n/a'} | "
            f"{(f'{diff:+.4f} ± ' + f4(r['sem'])) if st else 'n/a'} | {'' if not math.isfinite(z) else f'{z:+.1f}'} | "
            f"{f4(r['homogeneous'])} / {st[1] if st else 'n/a'} | {r['steady_start']:.3g} | "
            f"{slope_text(r)} | "
            f"{r['t_end']:.3f} | {duration(r['wall'])} | {r['threads']} | {r['stop']} |")
    for phi, job, state, why in sorted(missing):
        st = study_for(phi)
        verb = "not finished" if state in ("queued", "running", "leased") else "not run"
        out.append(f"| {phi:g} | | {verb}: {job} is {state}{(' (' + why + ')') if why else ''} | "
                   f"{st[0] if st else 'n/a'} | | | / {st[1] if st else 'n/a'} | | | | | | |")
    out.append("")
    out.append("SEM: batch means over the steady window (docs/analysis.md). A difference beyond about 2 SEM is "
               "not noise of this run; the study's own values carry their own, unstated, error. The slope is "
               "the least-squares trend of the steady window's batch means; *drifting* marks a trend beyond "
               "its standard error, which blocks a `sem_tol` stop.")
    out.append("")
    out.append("![slip against phi](validation.png)")
    out.append("")
    out.append(f"### Bin means ({BIN_S:g} s bins of slip / v_t)")
    out.append("")
    out.append("Whether a run still moved when it stopped: each bin's mean of the sampled slip / v_t.")
    out.append("")
    for r in rows:
        cells = ", ".join(f"{e:.1f}-{e + BIN_S:.1f}: {m:.3f}" for e, m in r["bins"])
        out.append(f"- phi {r['phi']:g}: {cells}")
    out.append("")
    if notes:
        out.append(notes.rstrip())
        out.append("")
    out.append("## How to regenerate")
    out.append("")
    out.append("```sh")
    out.append("# a server and workers (docs/service.md), then")
    out.append("SWEEP=$(build/bin/wetbed submit examples/validation-sweep.toml | awk '{print $1}')")
    out.append("build/bin/wetbed watch \"$SWEEP\"")
    out.append("scripts/validation-report.py --sweep \"$SWEEP\" -o docs/validation.md")
    out.append("```")
    out.append("")
    out.append("A job that has not succeeded is listed as not run; rerun the script when it has.")
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--sweep", help="a sweep on the server (sweeps/N)")
    src.add_argument("--results", nargs="+", help="result files already downloaded")
    ap.add_argument("-o", "--out", default="docs/validation.md", help="the report (the plot goes beside it)")
    ap.add_argument("--client", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "build",
                                                      "bin", "wetbed"), help="the wetbed client binary")
    ap.add_argument("--notes", default="docs/validation-notes.md",
                    help="hand-written explanation copied into the report when the file exists")
    a = ap.parse_args()
    # The command as a reader would type it (no local paths of the client or notes).
    command = "scripts/validation-report.py " + (f"--sweep {a.sweep}" if a.sweep else "--results " + " ".join(
        os.path.basename(p) for p in a.results)) + f" -o {a.out}"
    with tempfile.TemporaryDirectory() as work:
        if a.sweep:
            rows, missing = from_sweep(a.client, a.sweep, work)
        else:
            rows, missing = [read_result(p) for p in a.results], []
    if not rows and not missing:
        die("no results to report")
    wet = [r["path"] for r in rows if r["wet"]]
    if wet:
        die("the study's values are for dry beds; wet results given: " + ", ".join(wet))
    notes = open(a.notes).read() if a.notes and os.path.exists(a.notes) else ""
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    png = os.path.join(os.path.dirname(a.out) or ".", "validation.png")
    md = report(rows, missing, command, notes)
    with open(a.out + ".tmp", "w") as f:
        f.write(md)
    os.replace(a.out + ".tmp", a.out)
    if rows:
        write_plot(png, rows)
    print(f"wrote {a.out}" + (f" and {png}" if rows else ""))


if __name__ == "__main__":
    main()
