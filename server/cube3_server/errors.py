"""Errors the host raises, each carrying the gRPC status code the servicers answer with."""
from __future__ import annotations

import grpc


class ServiceError(Exception):
    """An error a client can act on: a status code and a message naming the field and value."""

    code = grpc.StatusCode.INTERNAL

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class InvalidArgument(ServiceError):
    code = grpc.StatusCode.INVALID_ARGUMENT


class NotFound(ServiceError):
    code = grpc.StatusCode.NOT_FOUND


class AlreadyExists(ServiceError):
    code = grpc.StatusCode.ALREADY_EXISTS


class ResourceExhausted(ServiceError):
    code = grpc.StatusCode.RESOURCE_EXHAUSTED


class PermissionDenied(ServiceError):
    code = grpc.StatusCode.PERMISSION_DENIED


class FailedPrecondition(ServiceError):
    code = grpc.StatusCode.FAILED_PRECONDITION


class Unavailable(ServiceError):
    code = grpc.StatusCode.UNAVAILABLE


def status_of(exc: BaseException) -> tuple[grpc.StatusCode, str] | None:
    """The status for an exception from the host or the device (ValueError/TypeError are bad input)."""
    if isinstance(exc, ServiceError):
        return exc.code, exc.message
    if isinstance(exc, (ValueError, TypeError)):
        return grpc.StatusCode.INVALID_ARGUMENT, str(exc)
    if isinstance(exc, MemoryError):
        return grpc.StatusCode.RESOURCE_EXHAUSTED, "out of memory"
    if isinstance(exc, OSError):
        import errno

        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return grpc.StatusCode.RESOURCE_EXHAUSTED, f"storage full, nothing more was acknowledged: {exc}"
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            return grpc.StatusCode.FAILED_PRECONDITION, f"storage not writable, nothing more was acknowledged: {exc}"
        return grpc.StatusCode.UNAVAILABLE, f"storage error: {exc}"
    return None
