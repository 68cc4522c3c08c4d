"""Hypothesis strategies that build protobuf messages field by field from their descriptors.

`messages(descriptor)` draws any message of a type: each field is left unset or set to an
edge value of its kind (empty, huge, negative, NaN/inf, out-of-range enums, long repeated
lists, deep sub-messages), a oneof gets at most one member. `mutations(base)` starts from a
valid message and overwrites a random subset of its fields (recursively) with such values,
so that fuzzed values also reach the checks behind the first ones.

Field-name hints (HINTS) let strings that name things (session_id, dataset, name, path)
often be the real ones, so that calls get past the session lookup.
"""
from __future__ import annotations

import math

from google.protobuf import descriptor as D
from hypothesis import strategies as st

FD = D.FieldDescriptor

EDGE_FLOATS = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, -1e-300, 5e-324, 1e308, -1e308, math.inf, -math.inf, math.nan,
               2.0 ** 31, 2.0 ** 53 + 1, 1e-9, 4096.0, 0.999999, 1.000001]
EDGE_INTS = {
    FD.TYPE_INT32: [0, 1, -1, 2 ** 31 - 1, -(2 ** 31)],
    FD.TYPE_SINT32: [0, 1, -1, 2 ** 31 - 1, -(2 ** 31)],
    FD.TYPE_SFIXED32: [0, 1, -1, 2 ** 31 - 1, -(2 ** 31)],
    FD.TYPE_INT64: [0, 1, -1, 2 ** 63 - 1, -(2 ** 63), 2 ** 32],
    FD.TYPE_SINT64: [0, 1, -1, 2 ** 63 - 1, -(2 ** 63)],
    FD.TYPE_SFIXED64: [0, 1, -1, 2 ** 63 - 1, -(2 ** 63)],
    FD.TYPE_UINT32: [0, 1, 2, 3, 4, 7, 64, 4096, 4097, 65535, 2 ** 31, 2 ** 32 - 1],
    FD.TYPE_FIXED32: [0, 1, 2 ** 32 - 1],
    FD.TYPE_UINT64: [0, 1, 8, 64, 2 ** 32, 2 ** 63, 2 ** 64 - 1],
    FD.TYPE_FIXED64: [0, 1, 2 ** 64 - 1],
}
INT_RANGE = {
    FD.TYPE_INT32: (-(2 ** 31), 2 ** 31 - 1), FD.TYPE_SINT32: (-(2 ** 31), 2 ** 31 - 1),
    FD.TYPE_SFIXED32: (-(2 ** 31), 2 ** 31 - 1), FD.TYPE_INT64: (-(2 ** 63), 2 ** 63 - 1),
    FD.TYPE_SINT64: (-(2 ** 63), 2 ** 63 - 1), FD.TYPE_SFIXED64: (-(2 ** 63), 2 ** 63 - 1),
    FD.TYPE_UINT32: (0, 2 ** 32 - 1), FD.TYPE_FIXED32: (0, 2 ** 32 - 1),
    FD.TYPE_UINT64: (0, 2 ** 64 - 1), FD.TYPE_FIXED64: (0, 2 ** 64 - 1),
}
EDGE_STRINGS = ["", " ", ".", "..", "../../etc/passwd", "/etc/passwd", "a" * 129, "x" * 5000, "nul\x00byte",
                "ünïcødé-名前", "shell", "-dash", ".dot", "a/b", "a\\b", "%s%n", "\n", "grey", "hot", "ramp",
                "x" * 300_000]


class Hints:
    """Real values the fuzzer mixes in for fields with these names (filled in by the test)."""

    def __init__(self):
        self.strings: dict[str, list[str]] = {}

    def for_field(self, name: str) -> list[str]:
        return self.strings.get(name, [])


HINTS = Hints()


def _scalar(f: FD) -> st.SearchStrategy:
    t = f.type
    if t in (FD.TYPE_DOUBLE, FD.TYPE_FLOAT):
        s = st.one_of(st.sampled_from(EDGE_FLOATS), st.floats(allow_nan=True, allow_infinity=True),
                      st.floats(-100, 100))
        if t == FD.TYPE_FLOAT:  # values a float field can hold (others are rounded by the encoder)
            s = s.map(lambda v: v if not math.isfinite(v) or abs(v) < 3e38 else math.copysign(math.inf, v))
        return s
    if t in INT_RANGE:
        lo, hi = INT_RANGE[t]
        return st.one_of(st.sampled_from(EDGE_INTS[t]), st.integers(max(lo, -100), min(hi, 100)),
                         st.integers(lo, hi))
    if t == FD.TYPE_BOOL:
        return st.booleans()
    if t == FD.TYPE_ENUM:
        known = [v.number for v in f.enum_type.values]
        return st.one_of(st.sampled_from(known), st.integers(-3, max(known) + 3),
                         st.sampled_from([2 ** 31 - 1, -(2 ** 31)]))
    if t == FD.TYPE_STRING:
        hints = HINTS.for_field(f.name)
        s = st.one_of(st.sampled_from(EDGE_STRINGS), st.text(max_size=40))
        return st.one_of(st.sampled_from(hints), st.sampled_from(hints), s) if hints else s
    if t == FD.TYPE_BYTES:
        return st.one_of(st.binary(max_size=64), st.sampled_from([b"", bytes(8), bytes(4096), b"\xff" * 65536]),
                         st.integers(0, 3).map(lambda k: bytes(1 << (10 + 3 * k))))  # 1 KiB .. 512 KiB
    raise TypeError(f"no strategy for field type {t} of {f.full_name}")


def _value(f: FD, depth: int) -> st.SearchStrategy:
    if f.type == FD.TYPE_MESSAGE:
        return messages(f.message_type, depth + 1)
    return _scalar(f)


def _field(f: FD, depth: int) -> st.SearchStrategy:
    """A value for f, or a list of them for a repeated field (mostly short, sometimes long)."""
    one = _value(f, depth)
    if not f.is_repeated:
        return one
    if f.type == FD.TYPE_MESSAGE:
        return st.lists(one, max_size=8 if depth < 2 else 2)
    return st.one_of(st.lists(one, max_size=4), st.lists(one, min_size=3, max_size=3),
                     st.tuples(one, st.integers(5, 20_000)).map(lambda vn: [vn[0]] * vn[1]))


def _assign(msg, f: FD, value) -> None:
    if f.is_repeated:
        target = getattr(msg, f.name)
        del target[:]
        if f.type == FD.TYPE_MESSAGE:
            for v in value:
                target.add().CopyFrom(v)
        else:
            target.extend(value)
    elif f.type == FD.TYPE_MESSAGE:
        getattr(msg, f.name).CopyFrom(value)
    else:
        setattr(msg, f.name, value)


def _message_class(desc: D.Descriptor):
    from google.protobuf import message_factory

    return message_factory.GetMessageClass(desc)


@st.composite
def _build(draw, desc: D.Descriptor, depth: int, base=None):
    """A message of type desc: each field (or one member per oneof) set with some probability."""
    msg = _message_class(desc)()
    if base is not None:
        msg.CopyFrom(base)
    p_set = 0.5 if base is None else 0.25
    chosen_oneof = {o.name: draw(st.sampled_from([None] + [f.name for f in o.fields])) for o in desc.oneofs}
    for f in desc.fields:
        o = f.containing_oneof
        if o is not None and chosen_oneof.get(o.name) != f.name:
            continue
        if f.type == FD.TYPE_MESSAGE and depth >= 4:
            continue
        if not draw(st.booleans() if p_set == 0.5 else st.sampled_from([True, False, False, False])):
            continue
        if base is not None and f.type == FD.TYPE_MESSAGE and not f.is_repeated \
                and base.HasField(f.name) and draw(st.booleans()):
            # Recurse into a valid sub-message rather than replacing it.
            getattr(msg, f.name).CopyFrom(draw(_build(f.message_type, depth + 1, getattr(base, f.name))))
            continue
        _assign(msg, f, draw(_field(f, depth)))
    return msg


def messages(desc: D.Descriptor, depth: int = 0) -> st.SearchStrategy:
    """Any message of type desc."""
    return _build(desc, depth)


def mutations(base) -> st.SearchStrategy:
    """A valid message `base` with some fields replaced by fuzzed values."""
    return _build(base.DESCRIPTOR, 0, base)


def requests(base) -> st.SearchStrategy:
    """Half mutations of a valid request, half messages made from nothing."""
    return st.one_of(mutations(base), messages(base.DESCRIPTOR))
