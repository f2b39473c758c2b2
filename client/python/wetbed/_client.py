"""wetbed.Client: the SweepService of wetbed-server, as the C++ client
`wetbed` uses it (client/main.cpp), with the same environment variables."""
import collections
import hashlib
import math
import os
import time

import grpc

from . import _convert, _download
from ._errors import WetbedError, from_rpc_error
from .v1 import wetbed_pb2 as pb
from .v1 import wetbed_pb2_grpc as pb_grpc

DEFAULT_SERVER = "127.0.0.1:50051"
# Seconds between watch's polls, as `wetbed watch --interval` allows.
MIN_INTERVAL, MAX_INTERVAL = 0.1, 3600.0
# How long watch waits out an unreachable server (a restart) before it gives up.
WATCH_RETRY_SECONDS = 60.0
# Errors worth waiting out in watch: the server restarting or briefly overloaded.
TRANSIENT = frozenset({grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED})
SUBMIT_TIMEOUT = 120.0
DOWNLOAD_TIMEOUT = 3600.0
PAGE_SIZE = 500


def sweep_name(name):
    """"sweeps/N" for "sweeps/N", "N" or the int N."""
    if isinstance(name, bool) or not isinstance(name, (str, int)):
        raise TypeError(f"a sweep name is a str ('sweeps/N' or 'N') or an int, not {type(name).__name__}")
    name = str(name)
    return name if name.startswith("sweeps/") else "sweeps/" + name


def is_job(name):
    return isinstance(name, str) and "/jobs/" in name


def checked_seconds(what, seconds, low, high):
    """seconds as a float within low..high; ValueError naming what otherwise."""
    allowed = f"allowed {low:g} <= {what} <= {high:g} seconds"
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
        raise ValueError(f"{what} = {seconds!r} is not a finite number ({allowed})")
    if not low <= seconds <= high:
        raise ValueError(f"{what} = {seconds!r} is out of range: {allowed}")
    return float(seconds)


def read_token_file(path):
    try:
        with open(path, encoding="utf-8") as f:
            words = f.read().split()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"token_file = {str(path)!r}: cannot read the token: {e}") from e
    if not words:
        raise ValueError(f"token_file = {str(path)!r} is empty: it must hold the token")
    return words[0]


def resolve_token(token, token_file):
    """The token: token, else token_file's first word, else $WETBED_TOKEN
    (as the C++ client: --token, --token-file, then the environment)."""
    if token is not None and token_file is not None:
        raise ValueError("give token or token_file, not both")
    source = "token"
    if token is None and token_file is not None:
        token, source = read_token_file(token_file), "token_file"
    if token is None:
        token, source = os.environ.get("WETBED_TOKEN") or None, "WETBED_TOKEN"
    if not token:
        raise ValueError("no token given: pass token=... or token_file=... (the server writes "
                         "DATA_DIR/client.token), or set WETBED_TOKEN")
    # The token is secret: the message names where it came from, not its text.
    if not all(33 <= ord(ch) <= 126 for ch in token):
        raise ValueError(f"the token from {source} has a space or a character that is not printable ASCII "
                         "(a server token is 64 hex digits)")
    return token


def channel_credentials(tls_ca):
    """TLS credentials verifying the server with the PEM file tls_ca; None
    for a plain-text channel."""
    if not tls_ca:
        return None
    try:
        with open(tls_ca, "rb") as f:
            pem = f.read()
    except OSError as e:
        raise ValueError(f"tls_ca = {str(tls_ca)!r}: cannot read the TLS CA certificate: {e}") from e
    if not pem.strip():
        raise ValueError(f"tls_ca = {str(tls_ca)!r} is empty: it must hold a PEM certificate")
    return grpc.ssl_channel_credentials(root_certificates=pem)


class Client:
    """A connection to wetbed-server's SweepService.

    server: host:port, else $WETBED_SERVER, else 127.0.0.1:50051.
    token: the client token, else the first word of token_file, else
        $WETBED_TOKEN; none of them is a ValueError.
    tls_ca: for a server started with --tls-cert, the PEM CA (or server)
        certificate to verify it with; else $WETBED_TLS_CA; plain text
        without either.
    timeout: seconds each call may take (submit 120, downloads 3600).

    Names: a sweep is "sweeps/N", "N" or N; a job is "sweeps/N/jobs/K".
    Refused or failed calls raise WetbedError (code, message). Use it as a
    context manager, or call close().
    """

    def __init__(self, server=None, token=None, *, token_file=None, tls_ca=None, timeout=30.0):
        self.server = server or os.environ.get("WETBED_SERVER") or DEFAULT_SERVER
        self.timeout = checked_seconds("timeout", timeout, 0.001, 86400.0)
        self._metadata = (("authorization", "Bearer " + resolve_token(token, token_file)),)
        credentials = channel_credentials(tls_ca if tls_ca is not None else os.environ.get("WETBED_TLS_CA"))
        # gRPC waits up to 2 minutes between reconnection attempts by default;
        # watch waits out a server restart, so it must notice the server back soon.
        options = [("grpc.max_reconnect_backoff_ms", 5000)]
        if credentials is None:
            self._channel = grpc.insecure_channel(self.server, options=options)
        else:
            self._channel = grpc.secure_channel(self.server, credentials, options=options)
        self._stub = pb_grpc.SweepServiceStub(self._channel)

    def close(self):
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"wetbed.Client({self.server!r})"

    # ---- calls ---------------------------------------------------------------

    def _call(self, method, request, timeout=None):
        try:
            return method(request, metadata=self._metadata, timeout=timeout or self.timeout)
        except grpc.RpcError as e:
            raise from_rpc_error(e) from e

    def _get_sweep(self, name):
        return self._call(self._stub.GetSweep, pb.GetSweepRequest(name=sweep_name(name)))

    def _get_job(self, name, view=pb.JOB_VIEW_FULL):
        return self._call(self._stub.GetJob, pb.GetJobRequest(name=name, view=view))

    def _jobs(self, sweep, view=pb.JOB_VIEW_BASIC):
        """Every job of the sweep, in index order (all pages)."""
        jobs, token = [], ""
        while True:
            req = pb.ListJobsRequest(parent=sweep_name(sweep), page_size=PAGE_SIZE, page_token=token, view=view)
            resp = self._call(self._stub.ListJobs, req)
            jobs.extend(resp.jobs)
            token = resp.next_page_token
            if not token:
                return jobs

    def _sweeps(self):
        sweeps, token = [], ""
        while True:
            resp = self._call(self._stub.ListSweeps, pb.ListSweepsRequest(page_size=100, page_token=token))
            sweeps.extend(resp.sweeps)
            token = resp.next_page_token
            if not token:
                return sweeps

    def wait_ready(self, timeout=10.0):
        """Waits until the channel is connected; WetbedError UNAVAILABLE after timeout seconds."""
        timeout = checked_seconds("timeout", timeout, 0.0, 86400.0)
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise WetbedError(grpc.StatusCode.UNAVAILABLE,
                              f"cannot reach {self.server} within {timeout:g} s") from None

    # ---- commands --------------------------------------------------------------

    def submit(self, path, *, request_id=None):
        """Submits a sweep file; returns the sweep's name ("sweeps/N").

        The request id defaults to the file's SHA-256, so submitting an
        unchanged file again returns the sweep made the first time; pass
        another request_id to make a new sweep of it."""
        with open(path, "rb") as f:
            data = f.read()
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(f"{os.fspath(path)}: byte {e.start} is not UTF-8 (a sweep file is UTF-8 text)") from e
        req = pb.SubmitSweepRequest(
            sweep_toml=text,
            source_name=os.path.basename(os.fspath(path)),
            request_id=hashlib.sha256(data).hexdigest() if request_id is None else request_id)
        return self._call(self._stub.SubmitSweep, req, timeout=max(self.timeout, SUBMIT_TIMEOUT)).sweep.name

    def status(self, name=None):
        """Without a name: every sweep (a list of dicts). A sweep: its dict
        with "jobs". A job: its dict with "attempts" and "scene_toml". The
        keys are those of `wetbed --json status` (client/README.md); times
        are datetimes in UTC, values the server did not set are None."""
        if name is None:
            return [_convert.sweep_dict(s) for s in self._sweeps()]
        if is_job(name):
            return _convert.job_dict(self._get_job(name), full=True)
        sweep = _convert.sweep_dict(self._get_sweep(name))
        sweep["jobs"] = [_convert.job_dict(j) for j in self._jobs(name)]
        return sweep

    def watch(self, sweep, interval=2.0):
        """An iterator of updates of the sweep, polled every interval
        seconds (0.1 to 3600), one each time something changed; it ends
        after the update with "done": True (every job finished).

        An update: {"sweep", "state", "total", "finished", "succeeded",
        "failed", "cancelled", "fraction", "done", "jobs": [{"job", "state",
        "fraction", "slip_over_vt", "slip_over_vt_sem", "failure_reason"}]}.
        Once the server has answered, an unreachable server (a restart) is
        waited out for about a minute."""
        interval = checked_seconds("interval", interval, MIN_INTERVAL, MAX_INTERVAL)
        return self._watch(sweep_name(sweep), interval)

    def _watch(self, name, interval):
        reached, failing_since, previous = False, None, None
        while True:
            try:
                # Jobs first: a sweep read after them is at least as far along.
                jobs = self._jobs(name)
                sweep = self._get_sweep(name)
            except WetbedError as e:
                # Before the first answer an error is the caller's (a wrong
                # address or name): raise at once.
                if not reached or e.code not in TRANSIENT:
                    raise
                failing_since = failing_since or time.monotonic()
                if time.monotonic() - failing_since > WATCH_RETRY_SECONDS:
                    raise
                time.sleep(max(interval, 2.0))
                continue
            reached, failing_since = True, None
            update = _convert.watch_update(sweep, jobs)
            if update != previous:
                yield update
                previous = update
            if update["done"]:
                return
            time.sleep(interval)

    def results(self, sweep):
        """One dict per job, in index order, all with the same keys: "job",
        "state", the swept values (axis order), "replicate", the summary
        numbers (restitution, slip_over_vt_mean, ...; booleans such as
        steady as 0.0 / 1.0), "failure_reason". None where a job has no
        value: no result yet, or an unsteady run's slip_over_vt_sem."""
        axis_keys = list(self._get_sweep(sweep).axis_keys)
        return _convert.result_rows(self._jobs(sweep), axis_keys)

    def results_frame(self, sweep):
        """results() as a pandas DataFrame, one row per job (needs pandas:
        Debian's python3-pandas)."""
        try:
            import pandas
        except ImportError as e:
            raise ImportError(
                "wetbed.Client.results_frame needs pandas, which is not installed: install python3-pandas "
                "(Debian) or use results(), which gives the same rows as dicts") from e
        axis_keys = list(self._get_sweep(sweep).axis_keys)
        jobs = self._jobs(sweep)
        return pandas.DataFrame(_convert.result_rows(jobs, axis_keys),
                                columns=_convert.result_columns(jobs, axis_keys))

    def download(self, name, folder=".", *, overwrite=False):
        """Downloads the result files of a sweep's succeeded jobs (or of one
        job) into folder as sweeps-N-jobs-K.h5, each checked against its
        SHA-256 (ChecksumError otherwise: nothing written) and written
        atomically. A file already there with the same content is left
        ("unchanged"); one with other content raises FileExistsError unless
        overwrite. Returns one dict per job of the sweep, in index order:
        {"job", "state", "path", "status": written | unchanged | skipped,
        "bytes", "sha256"} (skipped: a job without a result; path, bytes and
        sha256 None). A job that has not succeeded, or a sweep none of whose
        jobs has, is WetbedError FAILED_PRECONDITION."""
        if is_job(name):
            jobs = [self._get_job(name, pb.JOB_VIEW_BASIC)]
            if jobs[0].state != pb.Job.SUCCEEDED:
                raise WetbedError(grpc.StatusCode.FAILED_PRECONDITION,
                                  f"{jobs[0].name} is {_convert.job_state_name(jobs[0].state)}: no result to download")
        else:
            jobs = self._jobs(name)
            if not any(j.state == pb.Job.SUCCEEDED for j in jobs):
                by_state = collections.Counter(_convert.job_state_name(j.state) for j in jobs)
                states = ", ".join(f"{n} {s}" for s, n in sorted(by_state.items()))
                raise WetbedError(grpc.StatusCode.FAILED_PRECONDITION,
                                  f"{sweep_name(name)} has nothing to download: no job has succeeded ({states})")
        os.makedirs(folder, exist_ok=True)
        done = []
        for j in jobs:
            if j.state != pb.Job.SUCCEEDED:
                done.append({"job": j.name, "state": _convert.job_state_name(j.state), "path": None,
                             "status": "skipped", "bytes": None, "sha256": None})
                continue
            done.append(_download.download_job(j, folder, overwrite, self._result_stream))
        return done

    def _result_stream(self, job_name):
        """The DownloadResult chunks of one job; errors as WetbedError."""
        try:
            yield from self._stub.DownloadResult(pb.DownloadResultRequest(name=job_name), metadata=self._metadata,
                                                 timeout=max(self.timeout, DOWNLOAD_TIMEOUT))
        except grpc.RpcError as e:
            raise from_rpc_error(e) from e

    def cancel(self, name, reason=""):
        """Cancels a sweep's queued and running jobs, or one job; returns the
        sweep's or job's dict as the server left it."""
        if is_job(name):
            return _convert.job_dict(self._call(self._stub.CancelJob, pb.CancelJobRequest(name=name, reason=reason)))
        sweep = self._call(self._stub.CancelSweep, pb.CancelSweepRequest(name=sweep_name(name), reason=reason))
        return _convert.sweep_dict(sweep)

    def retry(self, name):
        """A job: queues it again (it must be FAILED or CANCELLED) and returns
        its dict. A sweep: queues every FAILED job of it again and returns
        their dicts (an empty list when none failed); a job the server
        refuses raises WetbedError once the others have been queued."""
        if is_job(name):
            return _convert.job_dict(self._call(self._stub.RetryJob, pb.RetryJobRequest(name=name)))
        queued, refused = [], []
        for j in self._jobs(name):
            if j.state != pb.Job.FAILED:
                continue
            try:
                queued.append(_convert.job_dict(self._call(self._stub.RetryJob, pb.RetryJobRequest(name=j.name))))
            except WetbedError as e:
                refused.append((j.name, e))
        if refused:
            first = refused[0][1]
            names = "; ".join(f"{n}: {e.message}" for n, e in refused)
            raise WetbedError(first.code, f"{len(refused)} of {len(refused) + len(queued)} failed jobs of "
                                          f"{sweep_name(name)} were not queued again ({names})")
        return queued
