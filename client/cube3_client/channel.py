"""Channel options, chunk sizes and the queue-fed request iterator of the client's streams."""
from __future__ import annotations

import asyncio

from cube3 import vocabulary as voc

MiB = 1 << 20
DEFAULT_CHUNK = 4 * MiB
# Ping every 30 s only while calls are active: above the server's 10 s minimum ping interval.
KEEPALIVE_OPTIONS = [
    ("grpc.keepalive_time_ms", 30_000),
    ("grpc.keepalive_timeout_ms", 20_000),
    ("grpc.keepalive_permit_without_calls", 0),
    ("grpc.http2.max_pings_without_data", 0),
]
CHANNEL_OPTIONS = KEEPALIVE_OPTIONS + [
    ("grpc.max_receive_message_length", voc.MAX_WIRE_IMAGE_SIDE ** 2 * 16 + MiB),  # the largest frame the server sends
    ("grpc.max_send_message_length", DEFAULT_CHUNK + 64 * 1024),
]


async def drain(queue: asyncio.Queue):
    """A request iterator fed by a queue; None ends it."""
    while True:
        msg = await queue.get()
        if msg is None:
            return
        yield msg
