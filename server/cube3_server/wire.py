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

from cube3_wire.slab import parse_slab_request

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
