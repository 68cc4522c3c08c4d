"""The servicers' edge: what every client-streamed rpc does before the host sees its messages."""
from __future__ import annotations

from .errors import InvalidArgument


async def first_message(requests, oneof: str, kind: str, rpc: str):
    """(iterator, first message's `kind` part) of a client stream whose first message must be `kind`."""
    it = requests.__aiter__()
    try:
        first = await it.__anext__()
    except StopAsyncIteration:
        raise InvalidArgument(f"{rpc}: the stream is empty; the first message must be a {kind}") from None
    got = first.WhichOneof(oneof)
    if got != kind:
        raise InvalidArgument(f"{rpc}: the first message must be a {kind}, got {got}")
    return it, getattr(first, kind)
