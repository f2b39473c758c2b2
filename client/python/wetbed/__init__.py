"""wetbed: a Python client of the wetbed sweep service (wetbed-server).

    import wetbed

    with wetbed.Client("127.0.0.1:50051") as client:   # token from $WETBED_TOKEN
        sweep = client.submit("examples/demo-sweep.toml")  # "sweeps/1"
        for update in client.watch(sweep):
            print(update["finished"], "of", update["total"], "finished")
        rows = client.results(sweep)        # one dict per job
        client.download(sweep, "results/")  # checked against SHA-256

Calls the server refuses, or that cannot reach it, raise WetbedError with the
gRPC status code and the server's message. The generated gRPC stubs are
wetbed.v1.wetbed_pb2 and wetbed.v1.wetbed_pb2_grpc (built from
proto/wetbed/v1/wetbed.proto), the same modules proto/README.md's protoc
command writes. See client/README.md.
"""
from ._client import DEFAULT_SERVER, Client
from ._errors import ChecksumError, WetbedError

__all__ = ["Client", "WetbedError", "ChecksumError", "DEFAULT_SERVER"]
