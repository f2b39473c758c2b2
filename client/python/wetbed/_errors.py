"""The exceptions of the wetbed package."""
import grpc


class WetbedError(Exception):
    """A call that the server refused or that could not reach the server.

    code: the grpc.StatusCode (NOT_FOUND, INVALID_ARGUMENT, UNAVAILABLE, ...);
    message: the server's message (for INVALID_ARGUMENT it names the line and
    key of the sweep file). str() gives "CODE: message".
    """

    def __init__(self, code, message):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message


class ChecksumError(WetbedError):
    """A downloaded result file whose size or SHA-256 differs from the
    server's record; nothing was written. Its code is DATA_LOSS."""

    def __init__(self, message):
        super().__init__(grpc.StatusCode.DATA_LOSS, message)


def from_rpc_error(error):
    """The WetbedError for a grpc.RpcError raised by a call."""
    code = error.code() if callable(getattr(error, "code", None)) else None
    details = error.details() if callable(getattr(error, "details", None)) else None
    if code is None:
        code = grpc.StatusCode.UNKNOWN
    return WetbedError(code, details or str(error))
