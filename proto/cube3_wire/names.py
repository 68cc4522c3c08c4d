"""Proto enums <-> the names of cube3.vocabulary, derived from the one vocabulary.

Each enum value is named after its vocabulary word (MODE_MIP <-> "mip", FORMAT_EXR_HALF <->
"exr_half"); the tables below are built by that rule and checked at import, so a mode, an
encoding or a dtype added to one side and not the other fails loudly instead of drifting.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from cube3 import vocabulary as voc

from .v1 import acquisition_pb2 as apb, render_pb2 as pb


def _table(enum_type, prefix: str, words, word_of=lambda w: w) -> dict[str, Any]:
    table = {w: enum_type.Value(prefix + str(word_of(w)).upper()) for w in words}
    known = {v for k, v in enum_type.items() if not k.endswith("_UNSPECIFIED")}
    missing = sorted(enum_type.Name(v) for v in known - set(table.values()))
    if missing:
        raise RuntimeError(f"{enum_type.DESCRIPTOR.full_name} values {missing} have no word in cube3.vocabulary")
    return table


MODE_ENUM: dict[str, pb.Mode] = _table(pb.Mode, "MODE_", voc.MODES)
GRADIENT_ENUM: dict[str, pb.Gradient] = _table(pb.Gradient, "GRADIENT_", voc.GRADIENTS)
FORMAT_ENUM: dict[str, pb.Format] = _table(pb.Format, "FORMAT_", voc.ENCODINGS)
POLICY_ENUM: dict[str, apb.BackPressure] = _table(apb.BackPressure, "", voc.BACK_PRESSURE)
DTYPE_ENUM_BY_NAME: dict[str, pb.DType] = _table(pb.DType, "DTYPE_", voc.DTYPES)

# Decoding: the enum number -> the word; UNSPECIFIED (0) means the vocabulary's default.
MODES = {v: k for k, v in MODE_ENUM.items()} | {pb.MODE_UNSPECIFIED: voc.DEFAULT_MODE}
GRADIENTS = {v: k for k, v in GRADIENT_ENUM.items()} | {pb.GRADIENT_UNSPECIFIED: voc.DEFAULT_GRADIENT}
FORMATS = {v: k for k, v in FORMAT_ENUM.items()} | {pb.FORMAT_UNSPECIFIED: voc.DEFAULT_ENCODING}
POLICIES = {v: k for k, v in POLICY_ENUM.items()}

# Voxel types on the wire are little-endian.
DTYPES = {DTYPE_ENUM_BY_NAME[n]: np.dtype(n).newbyteorder("<") for n in voc.DTYPES}
DTYPE_ENUM = {dt: enum for enum, dt in DTYPES.items()}
