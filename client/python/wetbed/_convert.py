"""The API's messages as plain Python values: dicts with the keys of the C++
client's --json output (client/README.md), datetimes for times, None for
what the server did not set."""
import datetime

from .v1 import wetbed_pb2 as pb

FINISHED_STATES = frozenset({pb.Job.SUCCEEDED, pb.Job.FAILED, pb.Job.CANCELLED})

# Summary numbers in the order the C++ client's results table shows them;
# the others follow, sorted.
PREFERRED_NUMBERS = (
    "slip_over_vt_mean", "slip_over_vt_std", "slip_over_vt_sem", "steady", "Z_mean", "Z_std",
    "agglomerate_mean_size", "agglomerate_weighted_size", "domain_limited", "v_t",
    "restitution", "contact_time_s", "Z_final", "t_end_s", "wall_seconds",
)


def job_state_name(state):
    """"SUCCEEDED", "FAILED", ... for a Job.State number."""
    return pb.Job.State.Name(state)


def sweep_state_name(state):
    return pb.Sweep.State.Name(state)


def outcome_name(attempt):
    """"SUCCEEDED", "LEASE_EXPIRED", ...; "RUNNING" for an attempt not ended."""
    if attempt.outcome == pb.ATTEMPT_OUTCOME_UNSPECIFIED and not attempt.HasField("end_time"):
        return "RUNNING"
    return pb.AttemptOutcome.Name(attempt.outcome).removeprefix("ATTEMPT_OUTCOME_")


def value(v):
    """A SweepValue as float, int, str, bool or an (x, y, z) tuple."""
    kind = v.WhichOneof("kind")
    if kind == "vector_value":
        return (v.vector_value.x, v.vector_value.y, v.vector_value.z)
    return None if kind is None else getattr(v, kind)


def point(job):
    """The job's swept values, keys sorted."""
    return {k: value(job.point[k]) for k in sorted(job.point)}


def timestamp(message, field):
    """An aware UTC datetime, or None when the field is not set."""
    if not message.HasField(field):
        return None
    return getattr(message, field).ToDatetime(tzinfo=datetime.timezone.utc)


def optional(message, field):
    return getattr(message, field) if message.HasField(field) else None


def counts(c):
    return {"total": c.total, "queued": c.queued, "leased": c.leased, "running": c.running,
            "succeeded": c.succeeded, "failed": c.failed, "cancelled": c.cancelled}


def sweep_dict(s):
    return {
        "name": s.name,
        "display_name": s.display_name,
        "state": sweep_state_name(s.state),
        "job_counts": counts(s.job_counts),
        "axis_keys": list(s.axis_keys),
        "max_attempts": s.max_attempts,
        "priority": s.priority,
        "checkpoint_every": s.checkpoint_every,
        "request_id": s.request_id,
        "create_time": timestamp(s, "create_time"),
        "update_time": timestamp(s, "update_time"),
    }


def progress_dict(job):
    if not job.HasField("progress"):
        return None
    g = job.progress
    return {
        "fraction": g.fraction,
        "simulated_time_s": g.simulated_time_s,
        "t_end_s": g.t_end_s,
        "slip_over_vt": optional(g, "slip_over_vt"),
        "slip_over_vt_sem": optional(g, "slip_over_vt_sem"),
        "steady": g.steady,
        "wall_seconds": g.wall_seconds,
        "update_time": timestamp(g, "update_time"),
    }


def result_dict(job):
    if not job.HasField("result"):
        return None
    r = job.result
    return {
        "numbers": {k: r.numbers[k] for k in sorted(r.numbers)},
        "units": {k: r.units[k] for k in sorted(r.units)},
        "texts": {k: r.texts[k] for k in sorted(r.texts)},
        "file_size_bytes": r.file_size_bytes,
        "file_sha256": r.file_sha256,
    }


def estimate_dict(job):
    if not job.HasField("resource_estimate"):
        return None
    e = job.resource_estimate
    return {"particles": e.particles, "cells": e.cells, "memory_bytes": e.memory_bytes}


def attempt_dict(a):
    return {
        "number": a.number,
        "outcome": outcome_name(a),
        "message": a.message,
        "worker_id": a.worker_id,
        "host": a.host,
        "slurm_job_id": optional(a, "slurm_job_id"),
        "slurm_array_task_id": optional(a, "slurm_array_task_id"),
        "start_time": timestamp(a, "start_time"),
        "end_time": timestamp(a, "end_time"),
        "start_simulated_time_s": a.start_simulated_time_s,
        "end_simulated_time_s": a.end_simulated_time_s,
        "resumed_from_checkpoint": a.resumed_from_checkpoint,
        "log_tail_bytes": a.log_tail_bytes,
    }


def job_dict(j, full=False):
    """One job; with full (a JOB_VIEW_FULL answer) also its attempts and scene."""
    d = {
        "name": j.name,
        "index": j.index,
        "state": job_state_name(j.state),
        "point": point(j),
        "replicate": j.replicate,
        "seed": j.seed,
        "attempt_count": j.attempt_count,
        "max_attempts": j.max_attempts,
        "resumed_attempts": j.resumed_attempts,
        "estimate": estimate_dict(j),
        "checkpoint_simulated_time_s": optional(j, "checkpoint_simulated_time_s"),
        "checkpoint_size_bytes": optional(j, "checkpoint_size_bytes"),
        "failure_reason": j.failure_reason,
        "progress": progress_dict(j),
        "result": result_dict(j),
        "scene_hash": j.scene_hash,
        "create_time": timestamp(j, "create_time"),
        "update_time": timestamp(j, "update_time"),
    }
    if full:
        d["attempts"] = [attempt_dict(a) for a in j.attempts]
        d["scene_toml"] = j.scene_toml
    return d


def watch_update(sweep, jobs):
    """One update of watch: the sweep's state and counts, and each job's
    state, fraction done (1 once finished), slip estimate and failure reason."""
    rows = []
    for j in jobs:
        finished = j.state in FINISHED_STATES
        rows.append({
            "job": j.name,
            "state": job_state_name(j.state),
            "fraction": 1.0 if finished else j.progress.fraction,
            "slip_over_vt": optional(j.progress, "slip_over_vt"),
            "slip_over_vt_sem": optional(j.progress, "slip_over_vt_sem"),
            "failure_reason": j.failure_reason,
        })
    by_state = [j.state for j in jobs]
    finished = sum(s in FINISHED_STATES for s in by_state)
    return {
        "sweep": sweep.name,
        "state": sweep_state_name(sweep.state),
        "total": len(jobs),
        "finished": finished,
        "succeeded": by_state.count(pb.Job.SUCCEEDED),
        "failed": by_state.count(pb.Job.FAILED),
        "cancelled": by_state.count(pb.Job.CANCELLED),
        "fraction": sum(r["fraction"] for r in rows) / len(rows) if rows else 1.0,
        "done": finished == len(jobs),
        "jobs": rows,
    }


def result_numbers(job):
    """The job's summary numbers; an unsteady run's slip_over_vt_sem (stored
    as 0: there is no steady window to take it from) as None."""
    numbers = dict(job.result.numbers)
    if numbers.get("steady") == 0.0 and "slip_over_vt_sem" in numbers:
        numbers["slip_over_vt_sem"] = None
    return numbers


def result_columns(jobs, axis_keys):
    """The columns of results(): job, state, the sweep's axes in axis order
    (then other point keys such as seed, sorted), replicate, the summary
    numbers (the C++ client's order first, then sorted), failure_reason."""
    point_keys = set()
    number_keys = set()
    for j in jobs:
        point_keys.update(j.point)
        number_keys.update(j.result.numbers)
    axes = [k for k in axis_keys if k in point_keys]
    axes += sorted(point_keys - set(axes))
    numbers = [k for k in PREFERRED_NUMBERS if k in number_keys]
    numbers += sorted(number_keys - set(numbers))
    return ["job", "state"] + axes + ["replicate"] + numbers + ["failure_reason"]


def result_rows(jobs, axis_keys):
    """One dict per job, every dict with the same keys (result_columns);
    None where a job has no such value (no result yet, or another preset)."""
    columns = result_columns(jobs, axis_keys)
    rows = []
    for j in jobs:
        known = {"job": j.name, "state": job_state_name(j.state), "replicate": j.replicate,
                 "failure_reason": j.failure_reason}
        known.update(point(j))
        known.update(result_numbers(j))
        rows.append({c: known.get(c) for c in columns})
    return rows
