"""Messages on a stream socket: an 8-byte big-endian length and the serialized message, then an
8-byte length and a payload of raw bytes (voxels, an image) that protobuf never copies. Used
between the server and its MPI render group (proto/cube3/v1/group.proto)."""
from __future__ import annotations

import socket
import struct
from typing import TypeVar

from google.protobuf.message import Message

M = TypeVar("M", bound=Message)
_LEN = struct.Struct(">Q")


def send(sock: socket.socket, msg: Message, payload: bytes | memoryview = b"") -> None:
    body = msg.SerializeToString()
    size = memoryview(payload).nbytes
    sock.sendall(_LEN.pack(len(body)) + body + _LEN.pack(size))
    if size:
        sock.sendall(payload)


def _exact(sock: socket.socket, n: int) -> bytearray:
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = sock.recv_into(view[got:], n - got)
        if k == 0:
            raise ConnectionError("the other end closed the connection")
        got += k
    return buf


def receive_raw(sock: socket.socket) -> tuple[bytes, bytearray]:
    """The serialized message and the payload, unparsed (rank 0 broadcasts the message as it came)."""
    (n,) = _LEN.unpack(_exact(sock, 8))
    body = bytes(_exact(sock, n))
    (size,) = _LEN.unpack(_exact(sock, 8))
    return body, _exact(sock, size) if size else bytearray()


def receive(sock: socket.socket, kind: type[M]) -> tuple[M, bytearray]:
    body, payload = receive_raw(sock)
    msg = kind()
    msg.ParseFromString(body)
    return msg, payload
