"""The gRPC API wetbed.v1: the build writes wetbed_pb2.py (messages) and
wetbed_pb2_grpc.py (SweepServiceStub, WorkerServiceStub) here with protoc and
grpc_python_plugin, unchanged (client/python/CMakeLists.txt)."""
