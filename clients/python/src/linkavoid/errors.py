"""The exceptions of the package: one base class, one subclass per gRPC status the server uses.

Every exception raised by [`Client`][linkavoid.Client] for a refused request carries the
server's own message (for `INVALID_ARGUMENT`: the field path, then the reason) and, where the
message starts with a field path, that path on its own in `field`.
"""

from __future__ import annotations

import re

import grpc

__all__ = [
    "CancelledError",
    "DeadlineExceededError",
    "FailedPreconditionError",
    "InternalError",
    "InvalidArgumentError",
    "LinkAvoidError",
    "NotFoundError",
    "ResourceExhaustedError",
    "ServerProcessError",
    "ServiceError",
    "UnavailableError",
    "UnimplementedError",
    "error_from_code",
    "error_from_rpc",
]

# `q: robot iiwa14 has 7 joints, got 6`, `obstacles[3].sphere.radius: must be positive`.
_FIELD = re.compile(
    r"^([A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?)*): "
)


class LinkAvoidError(Exception):
    """The base class of every exception of the package."""


class ServerProcessError(LinkAvoidError):
    """The server binary is missing, failed to start, or did not become healthy in time."""


class ServiceError(LinkAvoidError):
    """The service refused a request or could not be reached.

    Attributes:
        code: the gRPC status code.
        message: the server's message, verbatim.
        field: the field path the message starts with (`q`, `obstacles[3].sphere.radius`), or
            `None` when it names none.
    """

    def __init__(self, code: grpc.StatusCode, message: str) -> None:
        self.code = code
        self.message = message
        match = _FIELD.match(message)
        self.field: str | None = match.group(1) if match else None
        super().__init__(f"{code.name}: {message}")


class InvalidArgumentError(ServiceError, ValueError):
    """`INVALID_ARGUMENT`: a bad value in the request; `field` names it."""


class NotFoundError(ServiceError, LookupError):
    """`NOT_FOUND`: an unknown robot (the message lists the known ones)."""


class ResourceExhaustedError(ServiceError):
    """`RESOURCE_EXHAUSTED`: too many obstacles, or a message too large."""


class FailedPreconditionError(ServiceError):
    """`FAILED_PRECONDITION`: the request is valid but cannot be served in this state."""


class UnimplementedError(ServiceError):
    """`UNIMPLEMENTED`: the server does not offer this call (e.g. Echo without --enable-echo)."""


class UnavailableError(ServiceError, ConnectionError):
    """`UNAVAILABLE`: the server cannot be reached."""


class DeadlineExceededError(ServiceError, TimeoutError):
    """`DEADLINE_EXCEEDED`: no answer within the client's timeout."""


class CancelledError(ServiceError):
    """`CANCELLED`: the call was cancelled (e.g. the session was closed)."""


class InternalError(ServiceError):
    """`INTERNAL` (or any other code): the server failed; its message says how."""


_BY_CODE: dict[grpc.StatusCode, type[ServiceError]] = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgumentError,
    grpc.StatusCode.OUT_OF_RANGE: InvalidArgumentError,
    grpc.StatusCode.NOT_FOUND: NotFoundError,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhaustedError,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPreconditionError,
    grpc.StatusCode.UNIMPLEMENTED: UnimplementedError,
    grpc.StatusCode.UNAVAILABLE: UnavailableError,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceededError,
    grpc.StatusCode.CANCELLED: CancelledError,
}
_BY_NUMBER: dict[int, grpc.StatusCode] = {code.value[0]: code for code in grpc.StatusCode}


def error_from_code(code: grpc.StatusCode | int, message: str) -> ServiceError:
    """The exception for a status `code` (enum or google.rpc.Code number) and its message."""
    if isinstance(code, int):
        code = _BY_NUMBER.get(code, grpc.StatusCode.UNKNOWN)
    return _BY_CODE.get(code, InternalError)(code, message)


def error_from_rpc(error: grpc.RpcError) -> ServiceError:
    """The exception for an error raised by a grpc call."""
    code = error.code() if isinstance(error, grpc.Call) else grpc.StatusCode.UNKNOWN
    details = error.details() if isinstance(error, grpc.Call) else None
    return error_from_code(code, details or str(error))
