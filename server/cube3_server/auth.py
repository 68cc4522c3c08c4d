"""Who is calling, and what they may call: bearer tokens mapped to principals with roles.

No token configured: every caller is the principal "anonymous", an admin (a server on a
trusted machine). One `--token`: that token is the principal "admin". A token file
(`--token-file`) maps several tokens to names and roles, one per line: `TOKEN NAME ROLE`
(`#` starts a comment). Roles, each with what the one before it may do:

- viewer: sessions, Describe, datasets (get, list), Render, StreamFrames, SortCells;
- producer: also Acquire, UploadVolume, UploadMesh, LoadVolume, and delete or publish the
  datasets it made;
- admin: also delete and publish the datasets of every other principal.

Health is exempt (probes and load balancers carry no token).
"""
from __future__ import annotations

import contextvars
import hmac
from dataclasses import dataclass
from pathlib import Path

import grpc

EXEMPT_PREFIXES = ("/grpc.health.v1.Health/",)
ROLES = ("viewer", "producer", "admin")
PRODUCER_METHODS = ("/cube3.v1.AcquisitionService/Acquire", "/cube3.v1.RenderService/UploadVolume",
                    "/cube3.v1.RenderService/UploadMesh", "/cube3.v1.RenderService/LoadVolume",
                    "/cube3.v1.RenderService/DeleteDataset", "/cube3.v1.RenderService/PublishDataset")


@dataclass(frozen=True)
class Principal:
    name: str
    role: str

    def may(self, role: str) -> bool:
        return ROLES.index(self.role) >= ROLES.index(role)


ANONYMOUS = Principal("anonymous", "admin")

# The principal of the rpc being served (set by the servicers for each call; the host reads it
# to refuse a session id that belongs to someone else). None: a direct caller of the host.
CALLER: contextvars.ContextVar[Principal | None] = contextvars.ContextVar("cube3_caller", default=None)


class Principals:
    """The token table; `of(metadata)` is the caller, None when a token is needed and wrong."""

    def __init__(self, tokens: dict[str, Principal] | None = None):
        self._tokens = {f"Bearer {t}".encode(): p for t, p in (tokens or {}).items()}

    @property
    def required(self) -> bool:
        return bool(self._tokens)

    @classmethod
    def single(cls, token: str | None) -> Principals:
        return cls({token: Principal("admin", "admin")} if token else None)

    @classmethod
    def read(cls, path: str | Path) -> Principals:
        tokens: dict[str, Principal] = {}
        for n, line in enumerate(Path(path).read_text().splitlines(), 1):
            words = line.split("#", 1)[0].split()
            if not words:
                continue
            if len(words) != 3 or words[2] not in ROLES:
                raise ValueError(f"{path}:{n}: expected 'TOKEN NAME ROLE' with ROLE one of {', '.join(ROLES)}")
            if words[0] in tokens:
                raise ValueError(f"{path}:{n}: the token of {words[1]!r} is listed twice")
            tokens[words[0]] = Principal(words[1], words[2])
        if not tokens:
            raise ValueError(f"{path}: no tokens")
        return cls(tokens)

    def of(self, metadata) -> Principal | None:
        if not self._tokens:
            return ANONYMOUS
        got = b""
        for key, value in metadata or ():
            if key == "authorization":
                got = value.encode() if isinstance(value, str) else value
        for expected, principal in self._tokens.items():  # every entry compared: no timing by position
            if hmac.compare_digest(got, expected):
                return principal
        return None


def needed_role(method: str) -> str:
    return "producer" if method in PRODUCER_METHODS else "viewer"


class BearerTokenInterceptor(grpc.aio.ServerInterceptor):
    """UNAUTHENTICATED without a known token; PERMISSION_DENIED for a method above the role."""

    def __init__(self, principals: Principals):
        self._principals = principals

    async def intercept_service(self, continuation, handler_call_details):
        method = handler_call_details.method or ""
        if method.startswith(EXEMPT_PREFIXES):
            return await continuation(handler_call_details)
        principal = self._principals.of(handler_call_details.invocation_metadata)
        if principal is None:
            has = any(k == "authorization" for k, _ in handler_call_details.invocation_metadata or ())
            return _deny(grpc.StatusCode.UNAUTHENTICATED,
                         "the bearer token is wrong" if has else "missing 'authorization: Bearer TOKEN' metadata")
        role = needed_role(method)
        if not principal.may(role):
            return _deny(grpc.StatusCode.PERMISSION_DENIED, f"{principal.name} (role {principal.role}) may not call "
                                                            f"{method.rsplit('/', 1)[-1]}: it needs the role {role}")
        return await continuation(handler_call_details)


def _deny(code: grpc.StatusCode, msg: str):
    async def refuse(request_or_iterator, context):
        await context.abort(code, msg)

    # The same refusal fits every rpc shape; gRPC only needs a handler of the right kind.
    return grpc.stream_stream_rpc_method_handler(refuse)
