"""A client that is not ours: Debian's python3-grpcio with the stubs that
proto/README.md's protoc command generates submits a sweep and reads its
status (run by python_package.sh).

Usage: python_client.py STUBS_DIR SERVER_ADDR TOKEN"""
import sys

sys.path.insert(0, sys.argv[1])
import grpc  # noqa: E402
from wetbed.v1 import wetbed_pb2, wetbed_pb2_grpc  # noqa: E402

SWEEP = """name = "from-python"
[scene]
preset = "binary-collision"
[sweep]
normal_speed = [0.1, 0.3, 0.5]
"""

channel = grpc.insecure_channel(sys.argv[2])
stub = wetbed_pb2_grpc.SweepServiceStub(channel)
auth = (("authorization", "Bearer " + sys.argv[3]),)
resp = stub.SubmitSweep(
    wetbed_pb2.SubmitSweepRequest(request_id="python-1", sweep_toml=SWEEP, source_name="python.toml"),
    metadata=auth, timeout=30)
name = resp.sweep.name
sweep = stub.GetSweep(wetbed_pb2.GetSweepRequest(name=name), metadata=auth, timeout=30)
assert sweep.job_counts.total == 3, sweep
jobs = stub.ListJobs(wetbed_pb2.ListJobsRequest(parent=name), metadata=auth, timeout=30)
assert len(jobs.jobs) == 3, jobs
try:
    stub.GetSweep(wetbed_pb2.GetSweepRequest(name=name), timeout=30)
    raise SystemExit("a call without a token was accepted")
except grpc.RpcError as e:
    assert e.code() == grpc.StatusCode.UNAUTHENTICATED, e.code()
print("python client:", name, wetbed_pb2.Sweep.State.Name(sweep.state), sweep.job_counts.total, "jobs")
