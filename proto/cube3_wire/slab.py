"""The Acquire slab message (AcquireRequest{slab: StepSlab}) written and read without the copies
protobuf's message classes make: a producer sends up to 4 MiB per slab, many per second.

encode_slab_request builds the bytes a client sends; parse_slab_request reads them on the
server into a FastSlabRequest whose data is a memoryview into the received bytes. Both follow
protobuf's wire format exactly; anything not laid out the plain way is left to protobuf.
"""
from __future__ import annotations


def _varint(v: int) -> bytes:
    v &= (1 << 64) - 1  # int64: two's complement, as protobuf encodes negative values
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def encode_slab_request(step: int, z0: int, z1: int, data, crc32c: int | None) -> bytes:
    """AcquireRequest{slab: StepSlab{step, z0, z1, data, crc32c}} in protobuf wire format, built
    with one copy of `data` (a bytes-like object): the message classes would copy it three times
    (bytes(), the message's own buffer, SerializeToString). Fields are written in field order
    with proto3's zero-default fields left out, as SerializeToString does."""
    head = bytearray()
    for field, v in ((1, step), (2, z0), (3, z1)):
        if v:
            head += bytes([field << 3]) + _varint(v)
    n = memoryview(data).nbytes
    if n:
        head += b"\x22" + _varint(n)
    tail = b"" if crc32c is None else b"\x28" + _varint(crc32c)
    inner = len(head) + n + len(tail)
    return b"".join((b"\x12", _varint(inner), head, data, tail))


# ---------------------------------------------------------------- Acquire slabs without copies
# An AcquireRequest carrying a StepSlab is parsed here without protobuf when it is laid out
# the plain way (one slab field holding fields 1..5 once each, no unknown fields): `data` is
# then a memoryview into the received bytes instead of two copies of up to 4 MiB (protobuf's
# parse, then the bytes object each `.data` access makes). Anything else, including every
# malformed message, goes to protobuf, which decides as before.

def _read_varint(buf, i: int, end: int) -> tuple[int, int]:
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

    def HasField(self, name: str) -> bool:  # protobuf's name
        if name != "crc32c":
            raise ValueError(f"StepSlab has no optional field {name!r}")
        return self._has_crc


class FastSlabRequest:
    __slots__ = ("slab",)

    def __init__(self, slab: FastSlab):
        self.slab = slab

    def WhichOneof(self, name: str):
        return "slab"


def parse_slab_request(raw: bytes) -> FastSlabRequest | None:
    """A StepSlab request parsed in place, or None (then protobuf parses it)."""
    try:
        n = len(raw)
        if n < 2 or raw[0] != 0x12:  # field 2 (slab), length-delimited
            return None
        size, i = _read_varint(raw, 1, n)
        if i + size != n:
            return None
        mv = memoryview(raw)
        vals: dict[int, object] = {}
        while i < n:
            key, i = _read_varint(raw, i, n)
            field, wt = key >> 3, key & 7
            if field in vals or not 1 <= field <= 5:
                return None
            if field == 4:
                if wt != 2:
                    return None
                ln, i = _read_varint(raw, i, n)
                if i + ln > n:
                    return None
                vals[4] = mv[i:i + ln]
                i += ln
            else:
                if wt != 0:
                    return None
                v, i = _read_varint(raw, i, n)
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
