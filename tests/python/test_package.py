"""The Python package wetbed without a server: the import (no clash with
grpcio), how a Client finds its token and checks its arguments, the
messages as dicts, results' rows, and download's file handling on made-up
streams. Run with PYTHONPATH=build/python (ctest python.package)."""
import datetime
import hashlib
import os
import sys
import tempfile
import unittest
from unittest import mock

import grpc

import wetbed
from wetbed import _convert, _download
from wetbed.v1 import wetbed_pb2 as pb

UNREACHABLE = "127.0.0.1:1"  # nothing listens: a call would be UNAVAILABLE
TOKEN = "ab" * 32


def read(path):
    with open(path, "rb") as f:
        return f.read()


def client(**kw):
    return wetbed.Client(UNREACHABLE, TOKEN, **kw)


class ImportTest(unittest.TestCase):
    def test_grpc_is_grpcio_and_the_stubs_are_the_protos(self):
        self.assertTrue(hasattr(grpc, "insecure_channel"), grpc.__file__)
        self.assertNotIn("grpc.health", sys.modules)
        self.assertEqual(pb.DESCRIPTOR.name, "wetbed/v1/wetbed.proto")
        self.assertEqual(pb.DESCRIPTOR.package, "wetbed.v1")
        from wetbed.v1 import wetbed_pb2_grpc
        self.assertTrue(hasattr(wetbed_pb2_grpc, "SweepServiceStub"))
        self.assertTrue(issubclass(wetbed.ChecksumError, wetbed.WetbedError))


class ClientArgumentsTest(unittest.TestCase):
    def test_token_from_the_environment_file_or_argument(self):
        with mock.patch.dict(os.environ, {"WETBED_TOKEN": "envtoken"}):
            self.assertEqual(wetbed.Client(UNREACHABLE)._metadata, (("authorization", "Bearer envtoken"),))
            self.assertEqual(wetbed.Client(UNREACHABLE, "given")._metadata[0][1], "Bearer given")
            with tempfile.NamedTemporaryFile("w", suffix=".token") as f:
                f.write("  filetoken\n")
                f.flush()
                self.assertEqual(wetbed.Client(UNREACHABLE, token_file=f.name)._metadata[0][1], "Bearer filetoken")

    def test_no_token_says_so(self):
        with mock.patch.dict(os.environ, {}, clear=True):
            with self.assertRaisesRegex(ValueError, "no token given.*WETBED_TOKEN"):
                wetbed.Client(UNREACHABLE)
        with mock.patch.dict(os.environ, {"WETBED_TOKEN": ""}):
            with self.assertRaisesRegex(ValueError, "no token given"):
                wetbed.Client(UNREACHABLE)

    def test_bad_token_sources_are_refused_without_echoing_the_token(self):
        with self.assertRaisesRegex(ValueError, "not both"):
            wetbed.Client(UNREACHABLE, "a", token_file="/nonexistent")
        with self.assertRaisesRegex(ValueError, r"token_file = '/nonexistent/t': cannot read"):
            wetbed.Client(UNREACHABLE, token_file="/nonexistent/t")
        with self.assertRaises(ValueError) as caught:
            wetbed.Client(UNREACHABLE, "secret value")
        self.assertIn("the token from token has a space", str(caught.exception))
        self.assertNotIn("secret", str(caught.exception))

    def test_server_from_the_environment(self):
        with mock.patch.dict(os.environ, {"WETBED_SERVER": "example:5"}):
            self.assertEqual(wetbed.Client(token=TOKEN).server, "example:5")
        with mock.patch.dict(os.environ, {}, clear=True):
            self.assertEqual(wetbed.Client(token=TOKEN).server, wetbed.DEFAULT_SERVER)

    def test_tls_ca_that_cannot_be_read(self):
        with self.assertRaisesRegex(ValueError, r"tls_ca = '/nonexistent/ca.pem': cannot read"):
            client(tls_ca="/nonexistent/ca.pem")
        with mock.patch.dict(os.environ, {"WETBED_TLS_CA": "/nonexistent/env.pem"}):
            with self.assertRaisesRegex(ValueError, "env.pem"):
                client()

    def test_ranges_are_checked_before_any_call(self):
        c = client()
        with self.assertRaisesRegex(ValueError, r"interval = 0.01 is out of range: allowed 0.1 <= interval <= 3600"):
            c.watch("sweeps/1", interval=0.01)
        with self.assertRaisesRegex(ValueError, "interval = nan is not a finite number"):
            c.watch(1, interval=float("nan"))
        with self.assertRaisesRegex(ValueError, "timeout = 0 is out of range"):
            client(timeout=0)

    def test_sweep_names(self):
        self.assertEqual(wetbed._client.sweep_name(3), "sweeps/3")
        self.assertEqual(wetbed._client.sweep_name("3"), "sweeps/3")
        self.assertEqual(wetbed._client.sweep_name("sweeps/3"), "sweeps/3")
        with self.assertRaises(TypeError):
            wetbed._client.sweep_name(True)

    def test_an_unreachable_server_is_a_wetbed_error_with_its_code(self):
        with self.assertRaises(wetbed.WetbedError) as caught:
            client(timeout=5).status()
        self.assertEqual(caught.exception.code, grpc.StatusCode.UNAVAILABLE)
        self.assertTrue(str(caught.exception).startswith("UNAVAILABLE: "), str(caught.exception))

    def test_results_frame_without_pandas(self):
        with mock.patch.dict(sys.modules, {"pandas": None}):
            with self.assertRaisesRegex(ImportError, "needs pandas.*python3-pandas"):
                client().results_frame("sweeps/1")


def job(index, state, numbers=None, point=None, failure="", progress=None):
    j = pb.Job(name=f"sweeps/1/jobs/{index}", index=index, state=state, replicate=index % 2, failure_reason=failure)
    for k, v in (point or {}).items():
        j.point[k].CopyFrom(v)
    if numbers is not None:
        j.result.numbers.update(numbers)
        j.result.file_sha256 = "0" * 64
    if progress is not None:
        j.progress.CopyFrom(progress)
    return j


class ConvertTest(unittest.TestCase):
    def test_values_of_every_kind(self):
        self.assertEqual(_convert.value(pb.SweepValue(double_value=0.5)), 0.5)
        self.assertEqual(_convert.value(pb.SweepValue(int64_value=18)), 18)
        self.assertEqual(_convert.value(pb.SweepValue(string_value="wen-yu")), "wen-yu")
        self.assertIs(_convert.value(pb.SweepValue(bool_value=False)), False)
        self.assertEqual(_convert.value(pb.SweepValue(vector_value=pb.Vec3(x=1, y=2, z=3))), (1.0, 2.0, 3.0))
        self.assertIsNone(_convert.value(pb.SweepValue()))

    def test_job_dict(self):
        j = job(3, pb.Job.RUNNING, point={"Bo": pb.SweepValue(double_value=2.5)},
                progress=pb.Progress(fraction=0.25, t_end_s=3.0))
        j.create_time.FromSeconds(1700000000)
        a = j.attempts.add(number=1, worker_id="w1", outcome=pb.ATTEMPT_OUTCOME_UNSPECIFIED)
        a.start_time.FromSeconds(1700000001)
        d = _convert.job_dict(j, full=True)
        self.assertEqual(d["state"], "RUNNING")
        self.assertEqual(d["point"], {"Bo": 2.5})
        self.assertEqual(d["progress"]["fraction"], 0.25)
        self.assertIsNone(d["progress"]["slip_over_vt"])  # not reported yet, not 0
        self.assertIsNone(d["result"])
        self.assertIsNone(d["update_time"])
        self.assertEqual(d["create_time"], datetime.datetime(2023, 11, 14, 22, 13, 20, tzinfo=datetime.timezone.utc))
        self.assertEqual(d["attempts"][0]["outcome"], "RUNNING")
        a.outcome = pb.ATTEMPT_OUTCOME_LEASE_EXPIRED
        a.end_time.FromSeconds(1700000002)
        self.assertEqual(_convert.job_dict(j, full=True)["attempts"][0]["outcome"], "LEASE_EXPIRED")
        self.assertNotIn("attempts", _convert.job_dict(j))

    def test_result_rows_have_the_same_keys_and_no_fake_sem(self):
        speed = lambda v: {"normal_speed": pb.SweepValue(double_value=v), "seed": pb.SweepValue(int64_value=7)}
        jobs = [
            job(0, pb.Job.SUCCEEDED, {"restitution": 0.9, "zeta": 1.0}, speed(0.1)),
            job(1, pb.Job.SUCCEEDED, {"slip_over_vt_mean": 0.4, "slip_over_vt_sem": 0.0, "steady": 0.0}, speed(0.2)),
            job(2, pb.Job.SUCCEEDED, {"slip_over_vt_mean": 0.5, "slip_over_vt_sem": 0.01, "steady": 1.0}, speed(0.3)),
            job(3, pb.Job.FAILED, None, speed(0.4), failure="solver error at step 5"),
        ]
        rows = _convert.result_rows(jobs, ["normal_speed"])
        self.assertEqual(list(rows[0]), ["job", "state", "normal_speed", "seed", "replicate", "slip_over_vt_mean",
                                         "slip_over_vt_sem", "steady", "restitution", "zeta", "failure_reason"])
        self.assertTrue(all(list(r) == list(rows[0]) for r in rows))
        self.assertEqual([r["normal_speed"] for r in rows], [0.1, 0.2, 0.3, 0.4])
        self.assertEqual(rows[0]["restitution"], 0.9)
        self.assertIsNone(rows[0]["slip_over_vt_mean"])
        self.assertIsNone(rows[1]["slip_over_vt_sem"])  # unsteady: no SEM, not 0
        self.assertEqual(rows[2]["slip_over_vt_sem"], 0.01)
        self.assertEqual((rows[3]["state"], rows[3]["failure_reason"]), ("FAILED", "solver error at step 5"))
        self.assertIsNone(rows[3]["restitution"])

    def test_watch_update(self):
        jobs = [job(0, pb.Job.SUCCEEDED, {}), job(1, pb.Job.RUNNING, progress=pb.Progress(fraction=0.5)),
                job(2, pb.Job.CANCELLED, failure="cancelled by the user")]
        u = _convert.watch_update(pb.Sweep(name="sweeps/1", state=pb.Sweep.RUNNING), jobs)
        self.assertEqual((u["total"], u["finished"], u["succeeded"], u["cancelled"], u["done"]), (3, 2, 1, 1, False))
        self.assertAlmostEqual(u["fraction"], 2.5 / 3)
        self.assertEqual(u["state"], "RUNNING")
        self.assertEqual(u["jobs"][2]["failure_reason"], "cancelled by the user")
        jobs[1].state = pb.Job.FAILED
        self.assertTrue(_convert.watch_update(pb.Sweep(), jobs)["done"])

    def test_rpc_error(self):
        class Refused(grpc.RpcError):
            def code(self):
                return grpc.StatusCode.NOT_FOUND

            def details(self):
                return "sweeps/9 not found"
        e = wetbed._errors.from_rpc_error(Refused())
        self.assertEqual((e.code, e.message, str(e)), (grpc.StatusCode.NOT_FOUND, "sweeps/9 not found",
                                                       "NOT_FOUND: sweeps/9 not found"))


class WatchTest(unittest.TestCase):
    """watch over a scripted server: polls give these job states in turn
    (an exception: that error instead)."""

    def watch(self, polls):
        c = client()
        polls = iter(polls)

        def jobs(name, view=None):
            self.assertEqual(name, "sweeps/4")
            states = next(polls)
            if isinstance(states, Exception):
                raise states
            return [job(i, s) for i, s in enumerate(states)]
        c._jobs = jobs
        c._get_sweep = lambda name: pb.Sweep(name="sweeps/4", state=pb.Sweep.RUNNING)
        with mock.patch("time.sleep") as sleep:
            updates = list(c.watch(4, interval=0.5))
        return updates, sleep

    def test_one_update_per_change_until_done(self):
        q, r, s = pb.Job.QUEUED, pb.Job.RUNNING, pb.Job.SUCCEEDED
        updates, sleep = self.watch([[q, q], [q, q], [r, q], [r, q], [s, r], [s, s], [s, s]])
        self.assertEqual([[j["state"] for j in u["jobs"]] for u in updates],
                         [["QUEUED", "QUEUED"], ["RUNNING", "QUEUED"], ["SUCCEEDED", "RUNNING"],
                          ["SUCCEEDED", "SUCCEEDED"]])
        self.assertEqual([u["done"] for u in updates], [False, False, False, True])
        self.assertEqual(sleep.call_count, 5)  # between the six polls, none after the last
        sleep.assert_called_with(0.5)

    def test_an_unreachable_server_is_waited_out_once_it_has_answered(self):
        down = wetbed.WetbedError(grpc.StatusCode.UNAVAILABLE, "connection refused")
        updates, _ = self.watch([[pb.Job.RUNNING], down, down, [pb.Job.SUCCEEDED]])
        self.assertEqual([u["done"] for u in updates], [False, True])
        with self.assertRaises(wetbed.WetbedError):
            self.watch([down])  # before any answer: at once
        with self.assertRaises(wetbed.WetbedError) as caught:
            self.watch([[pb.Job.RUNNING], wetbed.WetbedError(grpc.StatusCode.NOT_FOUND, "gone")])
        self.assertEqual(caught.exception.code, grpc.StatusCode.NOT_FOUND)


class DownloadTest(unittest.TestCase):
    DATA = b"HDF5 result " * 1000

    def setUp(self):
        self.folder = tempfile.mkdtemp()
        self.path = os.path.join(self.folder, "sweeps-1-jobs-0.h5")
        self.streams = 0

    def tearDown(self):
        for name in os.listdir(self.folder):
            os.unlink(os.path.join(self.folder, name))
        os.rmdir(self.folder)

    def job(self, recorded=None):
        j = pb.Job(name="sweeps/1/jobs/0", state=pb.Job.SUCCEEDED)
        j.result.file_sha256 = hashlib.sha256(self.DATA).hexdigest() if recorded is None else recorded
        return j

    def stream(self, data, announced=None):
        def open_stream(name):
            self.assertEqual(name, "sweeps/1/jobs/0")
            self.streams += 1
            sha = hashlib.sha256(self.DATA).hexdigest() if announced is None else announced
            for offset in range(0, len(data), 5000):
                chunk = pb.DownloadResultResponse(offset=offset, data=data[offset:offset + 5000])
                if offset == 0:
                    chunk.total_size_bytes, chunk.sha256 = len(self.DATA), sha
                yield chunk
        return open_stream

    def download(self, data=None, overwrite=False, job=None):
        return _download.download_job(job or self.job(), self.folder, overwrite, self.stream(data or self.DATA))

    def test_written_then_unchanged_without_a_transfer(self):
        d = self.download()
        self.assertEqual((d["status"], d["path"], d["bytes"]), ("written", self.path, len(self.DATA)))
        self.assertEqual(read(self.path), self.DATA)
        self.assertEqual(d["sha256"], hashlib.sha256(self.DATA).hexdigest())
        self.assertEqual(self.download()["status"], "unchanged")
        self.assertEqual(self.streams, 1)
        self.assertEqual(os.listdir(self.folder), ["sweeps-1-jobs-0.h5"])

    def test_a_damaged_transfer_writes_nothing(self):
        damaged = b"X" + self.DATA[1:]
        with self.assertRaisesRegex(wetbed.ChecksumError, "sweeps/1/jobs/0: the file does not match its checksum"):
            self.download(damaged)
        with self.assertRaises(wetbed.ChecksumError) as caught:
            self.download(self.DATA[:-1])  # short
        self.assertEqual(caught.exception.code, grpc.StatusCode.DATA_LOSS)
        self.assertEqual(os.listdir(self.folder), [])

    def test_other_content_is_kept_unless_overwrite(self):
        with open(self.path, "wb") as f:
            f.write(b"mine")
        with self.assertRaisesRegex(FileExistsError, "exists with other content.*overwrite=True"):
            self.download()
        self.assertEqual(read(self.path), b"mine")
        self.assertEqual(self.streams, 0)  # refused before any transfer
        self.assertEqual(self.download(overwrite=True)["status"], "written")
        self.assertEqual(read(self.path), self.DATA)

    def test_without_a_recorded_checksum_the_transfer_decides(self):
        with open(self.path, "wb") as f:
            f.write(self.DATA)
        self.assertEqual(self.download(job=self.job(recorded=""))["status"], "unchanged")
        with open(self.path, "wb") as f:
            f.write(b"mine")
        with self.assertRaises(FileExistsError):
            self.download(job=self.job(recorded=""))
        self.assertEqual(sorted(os.listdir(self.folder)), ["sweeps-1-jobs-0.h5"])  # no .part left


if __name__ == "__main__":
    unittest.main()
