"""Requests whose bytes are not a valid protobuf message answer INVALID_ARGUMENT.

grpc.aio runs the request deserializer inside the call and answers UNKNOWN ("Unexpected
DecodeError") when it raises, which tells a client nothing it can act on. This interceptor
gives every cube3 method a deserializer that returns an Undecodable marker instead, and a
handler that refuses the marker with INVALID_ARGUMENT naming the message type; in a client
stream the marker raises InvalidArgument where the servicer reads it, so the servicers'
usual error mapping answers.
"""
from __future__ import annotations

import grpc

from .errors import InvalidArgument

PREFIX = "/cube3.v1."
ACQUIRE = "/cube3.v1.AcquisitionService/Acquire"


class Undecodable:
    def __init__(self, what: str, exc: Exception):
        self.message = f"the request is not a valid {what} message ({type(exc).__name__}: {exc})"


def _safe(deserializer):
    what = getattr(getattr(deserializer, "__self__", None), "DESCRIPTOR", None)
    what = what.full_name if what is not None else "protobuf"

    def parse(raw: bytes):
        try:
            return deserializer(raw)
        except Exception as exc:  # DecodeError, and anything a broken message provokes
            return Undecodable(what, exc)
    return parse


# ---------------------------------------------------------------- Acquire slabs without copies
# An AcquireRequest carrying a StepSlab is parsed here without protobuf when it is laid out
# the plain way (one slab field holding fields 1..5 once each, no unknown fields): `data` is
# then a memoryview into the received bytes instead of two copies of up to 4 MiB (protobuf's
# parse, then the bytes object each `.data` access makes). Anything else, including every
# malformed message, goes to protobuf, which decides as before.

def _varint(buf, i: int, end: int) -> tuple[int, int]:
    v = shift = 0
    while True:
        if i >= end or shift > 63:
            raise ValueError("truncated varint")
        b = buf[i]
        i += 1
        v |= (b & 0x7F) << shift
        if b < 0x80:
            return v, i
        shift += 7


class FastSlab:
    """The fields of a StepSlab, as _receive reads them (data: a memoryview)."""

    __slots__ = ("step", "z0", "z1", "data", "crc32c", "_has_crc")

    def __init__(self, step, z0, z1, data, crc):
        self.step, self.z0, self.z1, self.data = step, z0, z1, data
        self._has_crc = crc is not None
        self.crc32c = crc or 0

    def HasField(self, name: str) -> bool:  # noqa: N802 (protobuf's name)
        if name != "crc32c":
            raise ValueError(f"StepSlab has no optional field {name!r}")
        return self._has_crc


class FastSlabRequest:
    __slots__ = ("slab",)

    def __init__(self, slab: FastSlab):
        self.slab = slab

    def WhichOneof(self, name: str):  # noqa: N802
        return "slab"


def parse_slab_request(raw: bytes) -> FastSlabRequest | None:
    """A StepSlab request parsed in place, or None (then protobuf parses it)."""
    try:
        n = len(raw)
        if n < 2 or raw[0] != 0x12:  # field 2 (slab), length-delimited
            return None
        size, i = _varint(raw, 1, n)
        if i + size != n:
            return None
        mv = memoryview(raw)
        vals: dict[int, object] = {}
        while i < n:
            key, i = _varint(raw, i, n)
            field, wt = key >> 3, key & 7
            if field in vals or not 1 <= field <= 5:
                return None
            if field == 4:
                if wt != 2:
                    return None
                ln, i = _varint(raw, i, n)
                if i + ln > n:
                    return None
                vals[4] = mv[i:i + ln]
                i += ln
            else:
                if wt != 0:
                    return None
                v, i = _varint(raw, i, n)
                if v >= 1 << 64:
                    return None  # an over-long varint: protobuf's truncation decides
                if field == 1:
                    v = v - (1 << 64) if v >= 1 << 63 else v  # int64
                elif v >= 1 << 32:
                    return None  # protobuf's uint32 truncation: leave it to protobuf
                vals[field] = v
        return FastSlabRequest(FastSlab(vals.get(1, 0), vals.get(2, 0), vals.get(3, 0), vals.get(4, mv[0:0]),
                                        vals.get(5)))
    except (ValueError, IndexError):
        return None


def _fast_acquire(parse):
    def fast(raw: bytes):
        if len(raw) >= 4096:
            msg = parse_slab_request(raw)
            if msg is not None:
                return msg
        return parse(raw)
    return fast


async def _checked(request_iterator):
    async for msg in request_iterator:
        if isinstance(msg, Undecodable):
            raise InvalidArgument(msg.message)
        yield msg


def _wrap(handler: grpc.RpcMethodHandler, method: str = "") -> grpc.RpcMethodHandler:
    des, ser = _safe(handler.request_deserializer), handler.response_serializer
    if method == ACQUIRE:
        des = _fast_acquire(des)
    if handler.unary_unary:
        fn = handler.unary_unary

        async def uu(request, context):
            if isinstance(request, Undecodable):
                await context.abort(grpc.StatusCode.INVALID_ARGUMENT, request.message)
            return await fn(request, context)
        return grpc.unary_unary_rpc_method_handler(uu, des, ser)
    if handler.unary_stream:
        fn = handler.unary_stream

        async def us(request, context):
            if isinstance(request, Undecodable):
                await context.abort(grpc.StatusCode.INVALID_ARGUMENT, request.message)
            async for item in fn(request, context):
                yield item
        return grpc.unary_stream_rpc_method_handler(us, des, ser)
    if handler.stream_unary:
        fn = handler.stream_unary

        async def su(request_iterator, context):
            return await fn(_checked(request_iterator), context)
        return grpc.stream_unary_rpc_method_handler(su, des, ser)
    fn = handler.stream_stream

    async def ss(request_iterator, context):
        async for item in fn(_checked(request_iterator), context):
            yield item
    return grpc.stream_stream_rpc_method_handler(ss, des, ser)


class DecodeErrorInterceptor(grpc.aio.ServerInterceptor):
    async def intercept_service(self, continuation, handler_call_details):
        handler = await continuation(handler_call_details)
        if handler is None or not (handler_call_details.method or "").startswith(PREFIX) \
                or handler.request_deserializer is None:
            return handler
        return _wrap(handler, handler_call_details.method)
