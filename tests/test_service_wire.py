"""The Acquire slab fast paths against protobuf: the client's one-copy encoder
(cube3_wire.slab.encode_slab_request) and the server's in-place parser
(cube3_wire.slab.parse_slab_request), on fresh random messages and random corruptions."""
from __future__ import annotations

import os
import random

import google_crc32c
import pytest

from cube3_wire.slab import encode_slab_request, parse_slab_request
from cube3_wire.v1 import acquisition_pb2 as apb

STEPS = [0, 1, 127, 128, 300, 2**40, -1, -2**63, 2**63 - 1]
U32 = [0, 1, 127, 128, 2**31, 2**32 - 1]


def fields(s):
    return (s.step, s.z0, s.z1, bytes(s.data), s.HasField("crc32c"), s.crc32c)


def reference(step, z0, z1, data, crc):
    m = apb.AcquireRequest(slab=apb.StepSlab(step=step, z0=z0, z1=z1, data=data))
    if crc is not None:
        m.slab.crc32c = crc
    return m


@pytest.mark.parametrize("seed", [int.from_bytes(os.urandom(4), "little")])
def test_encode_matches_protobuf_and_parse_round_trips(seed):
    rng = random.Random(seed)
    for _ in range(2000):
        step, z0, z1 = rng.choice(STEPS), rng.choice(U32), rng.choice(U32)
        data = os.urandom(rng.choice([0, 1, 100, 5000, 70000]))
        crc = rng.choice([None, 0, google_crc32c.value(data), 2**32 - 1])
        ref = reference(step, z0, z1, data, crc)
        raw = encode_slab_request(step, z0, z1, memoryview(data), crc)
        assert raw == ref.SerializeToString(), f"seed {seed}"
        fast = parse_slab_request(raw)
        assert fast is not None and fast.WhichOneof("msg") == "slab"
        assert fields(fast.slab) == fields(ref.slab), f"seed {seed}"


@pytest.mark.parametrize("seed", [int.from_bytes(os.urandom(4), "little")])
def test_parse_of_corrupted_bytes_agrees_with_protobuf_or_declines(seed):
    """Whatever the in-place parser accepts, protobuf parses to the same fields; the rest
    (None) goes to protobuf, which accepts or refuses it as before."""
    rng = random.Random(seed)
    accepted = 0
    for _ in range(4000):
        data = os.urandom(rng.choice([0, 3, 600]))
        crc = rng.choice([None, google_crc32c.value(data)])
        raw = bytearray(encode_slab_request(rng.choice(STEPS), rng.choice(U32), rng.choice(U32), data, crc))
        for _ in range(rng.randint(1, 3)):
            if not raw:
                break
            k = rng.randrange(len(raw))
            op = rng.randrange(3)
            if op == 0:
                raw[k] = rng.randrange(256)
            elif op == 1:
                del raw[k]
            else:
                raw.insert(k, rng.randrange(256))
        raw = bytes(raw)
        fast = parse_slab_request(raw)
        if fast is None:
            continue
        accepted += 1
        ref = apb.AcquireRequest.FromString(raw)  # must not raise: fast accepted it
        assert ref.WhichOneof("msg") == "slab", f"seed {seed}: {raw[:40].hex()}"
        assert fields(fast.slab) == fields(ref.slab), f"seed {seed}: {raw[:40].hex()}"
    assert accepted > 0


def test_parse_declines_what_it_does_not_handle():
    start = apb.AcquireRequest(start=apb.AcquireStart(dataset="x")).SerializeToString()
    assert parse_slab_request(start) is None
    slab = encode_slab_request(1, 0, 1, b"ab", 7)
    assert parse_slab_request(slab + b"\x12\x00") is None   # a second slab field (protobuf merges)
    assert parse_slab_request(slab[:-1]) is None            # truncated
    unknown = bytearray(slab)
    unknown[1] += 2
    assert parse_slab_request(bytes(unknown) + b"\x30\x01") is None  # unknown field 6 inside
    assert parse_slab_request(b"") is None
