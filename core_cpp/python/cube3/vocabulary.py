"""The one vocabulary: every name and limit a front end offers, defined once.

The device (cube3.device), the wire converters (cube3_wire), the server, the `cube3` command
and the browser viewer all take their lists, defaults and limits from here, so an option
means one thing everywhere. Pure Python: importing it loads nothing compiled.
"""
from __future__ import annotations

# The VCU operations (Cube-3 section 3.6): the projection modes of the ray cone.
MODES = ("composite", "mip", "minip", "xray", "depth_cue", "first_opaque")
DEFAULT_MODE = "composite"
# Modes that keep one sample value per ray (an extremum) or sum along it: a grey ramp shows them best.
PROJECTION_MODES = ("mip", "minip", "xray")

# Gradient estimators: central differences over 6, 10 or 26 neighbours.
GRADIENTS = ("6", "10", "26")
DEFAULT_GRADIENT = "6"

ENGINES = ("fast", "sim")
DEFAULT_ENGINE = "fast"

# Voxel types the device stores (numpy dtype names).
DTYPES = ("uint8", "uint16", "float32")

# Frame encodings on the wire; the default for streams and Render.
ENCODINGS = ("rgba8", "png", "jpeg", "exr_float", "exr_half", "h264")
# Encodings of a stream only: each frame depends on the frames before (H.264 P frames), so a
# unary Render cannot use them.
STREAM_ENCODINGS = ("h264",)
FRAME_ENCODINGS = tuple(e for e in ENCODINGS if e not in STREAM_ENCODINGS)  # what Render takes
QUALITY_ENCODINGS = ("jpeg", "h264")  # lossy: Encoding.quality applies (and falls while steering)
DEFAULT_ENCODING = "png"
DEFAULT_JPEG_QUALITY = 90

# Image sides: what the device renders, and what one frame on the wire may be (a 4096^2 EXR
# float frame is 256 MiB, the largest message the server sends).
MAX_IMAGE_SIDE = 16384
MAX_WIRE_IMAGE_SIDE = 4096
DEFAULT_IMAGE_SIZE = (512, 512)

MAX_CLIP_PLANES = 6

# Camera defaults (vtkCamera's).
DEFAULT_VIEW_ANGLE = 30.0
DEFAULT_PARALLEL_SCALE = 1.0

# Render defaults of the VCU registers (0 on the wire means these).
DEFAULT_DEPTH_CUE_WEIGHT = 0.99
DEFAULT_OPAQUE_THRESHOLD = 0.5

# Back-pressure policies of an acquisition stream.
BACK_PRESSURE = ("drop_oldest", "block")
DEFAULT_BACK_PRESSURE = "drop_oldest"


# The preset a mesh is drawn with when none is named (cube3.presets.bands): a colour map with
# translucent iso-bands, so that a field's structure shows and the inside stays visible.
DEFAULT_MESH_PRESET = "bands"


def default_preset(mode: str) -> str:
    """The preset a front end uses when none is named: a grey ramp for projections, an opaque
    surface for first_opaque (mr-brain's opacity never reaches its threshold), else mr-brain."""
    if mode in PROJECTION_MODES:
        return "mip-grey"
    return "surface" if mode == "first_opaque" else "mr-brain"
