"""Bearer-token check for every rpc except health (probes and load balancers carry no token)."""
from __future__ import annotations

import hmac

import grpc

EXEMPT_PREFIXES = ("/grpc.health.v1.Health/",)


class BearerTokenInterceptor(grpc.aio.ServerInterceptor):
    def __init__(self, token: str):
        self._expected = f"Bearer {token}".encode()

    async def intercept_service(self, continuation, handler_call_details):
        method = handler_call_details.method or ""
        if method.startswith(EXEMPT_PREFIXES):
            return await continuation(handler_call_details)
        got = b""
        for key, value in handler_call_details.invocation_metadata or ():
            if key == "authorization":
                got = value.encode() if isinstance(value, str) else value
        if hmac.compare_digest(got, self._expected):
            return await continuation(handler_call_details)
        return _deny(got)


def _deny(got: bytes):
    msg = "missing 'authorization: Bearer TOKEN' metadata" if not got else "the bearer token is wrong"

    async def refuse(request_or_iterator, context):
        await context.abort(grpc.StatusCode.UNAUTHENTICATED, msg)

    # The same refusal fits every rpc shape; gRPC only needs a handler of the right kind.
    return grpc.stream_stream_rpc_method_handler(refuse)
