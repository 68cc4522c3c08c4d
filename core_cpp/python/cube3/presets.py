"""Transfer-function presets: CT bone, CT skin, MR brain, MIP grey, label colours; a colour bar.

A preset turns the data it is applied to (its scalar range, percentiles, label values) into a
TransferFunction plus the mode and shading it is meant for:

    tf, mode, shading = cube3.presets.get("ct-bone").apply(volume_array)

CT presets are in Hounsfield units (DICOM rescale applied, as cube3.io does): their points
are the ones of 3D Slicer's "CT-Bone" and a skin ramp at the air/skin boundary (-500 HU).
MR and MIP presets work on any scale: their points sit at fractions of the robust range
(1st .. 99.5th percentile). Label colours give each distinct label its own colour (label 0
is transparent); the transfer function is a step per label, so a label's voxels show its
colour, and a 2D table over gradient magnitude hides the labels that tri-linear interpolation
passes through at the border of two non-adjacent labels.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .transfer_function import TransferFunction
from .vocabulary import DEFAULT_MESH_PRESET, default_preset

# Colour maps a front end offers over a window (the browser viewer's menu), as colour points
# (x, r, g, b) over x in [0, 1]; colormap() makes a transfer function of one. viridis, magma,
# bone and coolwarm are matplotlib's, sampled at nine points.
COLORMAPS: dict[str, tuple[tuple[float, float, float, float], ...]] = {
    "grey": ((0, 0, 0, 0), (1, 1, 1, 1)),
    "hot": ((0, 0, 0, 0), (0.4, 0.9, 0.1, 0), (0.8, 1, 0.9, 0), (1, 1, 1, 1)),
    "viridis": ((0, .267, .005, .329), (.125, .279, .175, .483), (.25, .23, .322, .546), (.375, .173, .449, .558),
                (.5, .128, .567, .551), (.625, .158, .684, .502), (.75, .369, .789, .383),
                (.875, .678, .864, .19), (1, .993, .906, .144)),
    "magma": ((0, .001, 0, .014), (.125, .113, .065, .277), (.25, .317, .072, .485), (.375, .513, .148, .508),
              (.5, .716, .215, .475), (.625, .904, .32, .388), (.75, .987, .536, .382), (.875, .997, .77, .535),
              (1, .987, .991, .75)),
    "bone": ((0, 0, 0, 0), (.375, .329, .333, .454), (.75, .662, .784, .784), (1, 1, 1, 1)),
    "coolwarm": ((0, .23, .299, .754), (.25, .554, .69, .996), (.5, .867, .864, .863), (.75, .957, .598, .477),
                 (1, .706, .016, .15)),
}


def colormap(name: str, scalar_range=None, opacity=(0.0, 0.5)) -> TransferFunction:
    """The colour map `name` over scalar_range (None: the volume's range), its opacity a linear
    ramp from opacity[0] at the range's low end to opacity[1] at its high end (clamped beyond)."""
    if name not in COLORMAPS:
        raise ValueError(f"colour map {name!r} is not one of {', '.join(COLORMAPS)}")
    lo, hi = opacity
    return TransferFunction(color=COLORMAPS[name], opacity=[(0, lo), (1, hi)],
                            range=None if scalar_range is None else tuple(scalar_range))


# 20 distinguishable colours (Tableau 20 order), cycled for more labels.
PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
    (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
    (196, 156, 148), (247, 182, 210), (199, 199, 199), (219, 219, 141), (158, 218, 229),
], dtype=np.float64) / 255.0


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    mode: str
    shading: bool
    build: Callable[[np.ndarray], TransferFunction]
    uses_data: bool = True  # False: the points are fixed (HU, or the volume's range); data unread

    def apply(self, data: np.ndarray, spacing=(1.0, 1.0, 1.0), extent: float | None = None
              ) -> tuple[TransferFunction, str, bool]:
        """(transfer function for these data, the preset's mode, whether it wants shading).
        extent: the object's size (its bounds' diagonal; default: a volume's, from data's shape
        and spacing), for presets whose opacity is relative to it (bands; a mesh passes its own)."""
        if self.name == "labels":
            return labels(data, spacing=spacing), self.mode, self.shading
        if self.name == "bands":
            size = extent if extent is not None else volume_extent(np.shape(data), spacing)
            return bands(np.asarray(data), size), self.mode, self.shading
        return self.build(np.asarray(data)), self.mode, self.shading


def _absolute(color, opacity) -> TransferFunction:
    """Points in data units (e.g. HU) -> a TransferFunction over their own range."""
    return TransferFunction.from_vtk(color, opacity)


def _relative(color, opacity, data) -> TransferFunction:
    """Points at fractions of the robust range [p1, p99.5] of the data."""
    lo, hi = robust_range(data)
    return TransferFunction(color=color, opacity=opacity, range=(lo, hi))


def robust_range(data: np.ndarray) -> tuple[float, float]:
    """(1st, 99.5th) percentile of a subsample of the voxels; (min, min + 1) if flat."""
    flat = np.asarray(data).reshape(-1)
    sample = flat[:: max(1, flat.size // 2_000_000)]
    lo, hi = (float(v) for v in np.percentile(sample, [1.0, 99.5]))
    if not hi > lo:
        lo, hi = float(flat.min()), float(flat.max())
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def ct_bone(data):
    # 3D Slicer's CT-Bone points (HU), opacity per mm.
    return _absolute([(-3024, 0, 0, 0), (-16.4458, 0.729412, 0.254902, 0.301961),
                      (641.385, 0.905882, 0.815686, 0.552941), (3071, 1, 1, 1)],
                     [(-3024, 0), (-16.4458, 0), (641.385, 0.715686), (3071, 0.705882)])


def ct_skin(data):
    # Air (-1000 HU) clear, skin/fat (-500 .. 0 HU) an opaque skin tone, bone white.
    return _absolute([(-1000, 0, 0, 0), (-500, 0.80, 0.55, 0.45), (0, 0.95, 0.80, 0.70), (500, 1, 0.95, 0.9),
                      (3071, 1, 1, 1)],
                     [(-1000, 0), (-600, 0), (-400, 0.6), (3071, 0.8)])


def mr_brain(data):
    return _relative([(0, 0, 0, 0), (0.3, 0.55, 0.25, 0.15), (0.6, 0.9, 0.6, 0.45), (1, 1, 0.95, 0.9)],
                     [(0, 0), (0.2, 0), (0.5, 0.08), (1, 0.4)], data)


def surface(data):
    # Opaque from the middle of the robust range up: first_opaque finds the first surface
    # brighter than that, over a clear background.
    return _relative([(0, 0.55, 0.5, 0.45), (0.5, 0.85, 0.8, 0.7), (1, 1, 0.97, 0.92)],
                     [(0, 0), (0.45, 0), (0.5, 1), (1, 1)], data)


def grey(data):
    # An opaque linear grey over the volume's own scalar range (range None: resolved by the device).
    return TransferFunction.grey_ramp()


def ramp(data):
    return TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (1, 0.5)])


def hot(data):
    return TransferFunction(color=COLORMAPS["hot"], opacity=[(0, 0), (1, 0.6)])


def mip_grey(data):
    # The brightness as opacity over white: over black the same grey as an opaque grey ramp,
    # and over a transparent background (PNG) no opaque box of the volume's bounds (opacity 0
    # at the bottom of the window). Windowed by percentiles as mr-brain is, so that a few
    # bright voxels (vessels, fat, the skull) do not make the rest of a MIP dark, nor a wide
    # range of dim ones make it white.
    return TransferFunction(color=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, 0), (1, 1)],
                            range=robust_range(data))


# matplotlib's viridis at five stops (perceptually uniform, readable in grey and by the colour-blind)
VIRIDIS = [(0.0, 0.267, 0.005, 0.329), (0.25, 0.229, 0.322, 0.546), (0.5, 0.128, 0.567, 0.551),
           (0.75, 0.369, 0.789, 0.383), (1.0, 0.993, 0.906, 0.144)]


def bands(data, extent: float, n: int = 5, width: float = 0.07, base: float = 0.1) -> TransferFunction:
    """viridis over the data's range, opacity in n translucent iso-bands over a faint base, so
    a field's structure shows in depth and the inside stays visible: the default look of a mesh.
    Opacity is per unit length relative to the object's size `extent` (its bounds' diagonal):
    crossing the whole object through nothing but a band's value gives 20 optical depths,
    through the base alone 2."""
    lo, hi = float(np.min(data)), float(np.max(data))
    depth = 20.0 / max(float(extent), 1e-12)
    points = [(0.0, base)]
    for i in range(n):
        c = (i + 0.5) / n
        points += [(c - width, base), (c, 1.0), (c + width, base)]
    points.append((1.0, base))
    opacity = [(x, float(1.0 - np.exp(-a * depth))) for x, a in points]
    return TransferFunction(color=VIRIDIS, opacity=opacity, range=(lo, hi if hi > lo else lo + 1.0))


def volume_extent(shape, spacing) -> float:
    """The diagonal of a (nz, ny, nx) volume's box in world units."""
    return float(np.linalg.norm([(n - 1) * s for n, s in zip(shape[::-1], spacing, strict=True)])) or 1.0


def labels(data, colours: dict | None = None, opacity: float = 1.0, spacing=(1.0, 1.0, 1.0)):
    """One colour per distinct value; value 0 transparent. colours: {value: (r, g, b[, a])} in [0, 1]."""
    from .io import label_values

    vals = label_values(np.asarray(data))
    if vals is None:
        raise ValueError("preset 'labels' needs a label volume: integer values, at most 256 distinct ones")
    return label_transfer_function(vals, colours, opacity, spacing)


def label_colour(value, colours: dict | None = None) -> tuple[float, float, float, float]:
    """The colour (r, g, b, a) of a label: from `colours`, else the palette; label 0 is clear."""
    if colours and value in colours:
        c = [float(x) for x in colours[value]]  # (r, g, b) or (r, g, b, a)
        return (c[0], c[1], c[2], c[3] if len(c) == 4 else 1.0)
    if value == 0:
        return (0.0, 0.0, 0.0, 0.0)
    r, g, b = PALETTE[(int(value) - 1) % len(PALETTE)]
    return (float(r), float(g), float(b), 1.0)


def label_transfer_function(values, colours: dict | None = None, opacity: float = 1.0,
                            spacing=(1.0, 1.0, 1.0)) -> TransferFunction:
    """Colour segmentation of a label volume as a 2D table over (value, gradient magnitude).

    Label v owns the values within 0.3 of the gap to its nearest neighbour label; samples
    there get its colour and opacity (label 0: clear). Tri-linear interpolation between two
    labels a and b passes through every label value in between; such a border has a gradient
    of |b - a| / spacing, so the table fades opacity out above 0.75 of the smallest label gap
    per voxel: borders between non-adjacent labels do not show the labels in between.
    """
    vals = np.unique(np.asarray(values, dtype=np.float64))
    lo, hi = float(vals[0]), float(vals[-1])
    if hi == lo:
        hi = lo + 1.0
    gaps = np.diff(vals) if vals.size > 1 else np.array([1.0])
    min_gap = float(gaps.min())
    nv = int(min(4096, max(16, round((hi - lo) / min_gap * 8) + 1)))
    x = lo + np.linspace(0.0, 1.0, nv) * (hi - lo)
    k = np.clip(np.searchsorted(vals, x), 1, max(1, vals.size - 1)) if vals.size > 1 else np.zeros(nv, int)
    if vals.size > 1:
        k = np.where(np.abs(x - vals[k - 1]) <= np.abs(x - vals[k]), k - 1, k)
    left = np.concatenate([[np.inf], gaps])[k]
    right = np.concatenate([gaps, [np.inf]])[k]
    band = np.maximum(0.3 * np.minimum(left, right), 1.5 * (hi - lo) / (nv - 1))
    row = np.zeros((nv, 4), np.float32)
    for i in np.nonzero(np.abs(x - vals[k]) <= band)[0]:
        v = vals[k[i]]
        r, g, b, a = label_colour(int(v) if float(v).is_integer() else v, colours)
        row[i] = (r, g, b, a * opacity)
    sp = min(float(s) for s in spacing)
    gradient_max = 2 * 0.75 * (min_gap / (hi - lo)) / sp
    table = np.stack([row, row, np.zeros_like(row)])  # g = 0, g = threshold, g = 2 threshold
    return TransferFunction(range=(lo, hi), table2d=table, gradient_max=gradient_max)


def label_steps(values, colours: dict | None = None, opacity: float = 1.0, band: float = 0.3) -> TransferFunction:
    """The 1D form of label colours (for clients that carry no 2D table): label v has its
    colour and opacity only within `band` of the gap around v, so most values that tri-linear
    interpolation passes through between two labels stay clear."""
    vals = np.unique(np.asarray(values, dtype=np.float64))
    lo, hi = float(vals[0]), float(vals[-1])
    if hi == lo:
        hi = lo + 1.0
    u = (vals - lo) / (hi - lo)
    gap = float(np.diff(u).min()) if u.size > 1 else 1.0
    eps = 1e-6
    color, alpha = [(0.0, 0.0, 0.0, 0.0)], [(0.0, 0.0)]
    for k, v in enumerate(vals):
        r, g, b, a = label_colour(int(v) if float(v).is_integer() else v, colours)
        for x, aa in ((u[k] - band * gap, 0.0), (u[k] - band * gap / 2, a * opacity),
                      (u[k] + band * gap / 2, a * opacity), (u[k] + band * gap, 0.0)):
            if color[-1][0] + eps < x < 1.0 - eps:
                color.append((x, r, g, b))
                alpha.append((x, aa))
    color.append((1.0, *color[-1][1:]))
    alpha.append((1.0, alpha[-1][1]))
    return TransferFunction(color=color, opacity=alpha, range=(lo, hi))


def read_label_colours(path) -> dict:
    """Label colours from a file: JSON {"3": [r, g, b(, a)], ...} or lines "value r g b [a]",
    colour components in [0, 1] or 0..255 (if any is > 1)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read label colours ({exc.strerror})") from exc
    rows = []
    try:
        if text.lstrip().startswith("{"):
            rows = [(float(k), *map(float, v)) for k, v in json.loads(text).items()]
        else:
            for line in text.splitlines():
                line = line.split("#")[0].strip()
                if line:
                    rows.append(tuple(float(x) for x in line.replace(",", " ").split()))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: label colours must be 'value r g b [a]' lines or JSON ({exc})") from None
    out = {}
    for row in rows:
        if len(row) not in (4, 5):
            raise ValueError(f"{path}: label colour row {row} must be value r g b [a]")
        c = np.asarray(row[1:], dtype=np.float64)
        if c[:3].max() > 1:
            c[:3] /= 255.0
        if c.min() < 0 or c.max() > 1:
            raise ValueError(f"{path}: label {row[0]:g} colour {row[1:]} is outside [0, 1] / 0..255")
        out[int(row[0]) if row[0].is_integer() else row[0]] = tuple(c.tolist())
    return out


PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("ct-bone", "CT in HU: bone opaque ivory, soft tissue faint (3D Slicer CT-Bone)", "composite", True, ct_bone,
           uses_data=False),
    Preset("ct-skin", "CT in HU: the skin surface (air/skin at -500 HU), shaded", "composite", True, ct_skin,
           uses_data=False),
    Preset("mr-brain", "MR (any scale): tissue by brightness, percentile-relative", "composite", True, mr_brain),
    Preset("mip-grey", "maximum intensity projection, linear grey over the 1st..99.5th percentile", "mip", False,
           mip_grey),
    Preset("surface", "the first surface brighter than the middle of the data's range, opaque, shaded "
           "(first_opaque; percentile-relative)", "first_opaque", True, surface),
    Preset("bands", "viridis with five translucent iso-bands, opacity relative to the object's size: the inside "
           "shows (the default for meshes)", "composite", False, lambda data: bands(data, 1.0)),
    Preset("labels", "label volume: one colour per label, label 0 clear (colour segmentation)", "composite",
           True, labels),
    Preset("grey", "linear grey, opaque, over the volume's scalar range", "composite", False, grey,
           uses_data=False),
    Preset("ramp", "linear grey, opacity rising to 0.5 over the volume's scalar range", "composite", False, ramp,
           uses_data=False),
    Preset("hot", "black-red-yellow-white heat colours over the volume's scalar range", "composite", False, hot,
           uses_data=False),
)}

@dataclass(frozen=True)
class PresetRef:
    """A preset named by a remote client: resolved against the data it is drawn on (the
    dataset's current step, on the server) exactly as the embedded renderer resolves it
    against a file. range, if given, replaces the preset's own range (--range)."""

    name: str
    range: tuple | None = None
    default: bool = False  # no transfer function was given: a mesh gets DEFAULT_MESH_PRESET instead

    def resolve(self, data: np.ndarray, spacing=(1.0, 1.0, 1.0), extent: float | None = None) -> TransferFunction:
        tf, _, _ = get(self.name).apply(data, spacing=spacing, extent=extent)
        return with_range(tf, self.range)

    def for_mesh(self) -> PresetRef:
        """The preset a mesh is drawn with: the mesh default when none was named."""
        return replace(self, name=DEFAULT_MESH_PRESET, default=False) if self.default else self


def with_range(tf: TransferFunction, scalar_range) -> TransferFunction:
    """tf over another scalar range (--range, TransferFunction.range_lo/hi on the wire); its
    points and 2D table unchanged. None keeps tf as it is."""
    return tf if scalar_range is None else replace(tf, range=tuple(scalar_range))


def get(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"preset {name!r} is not one of {', '.join(PRESETS)}") from None


def default_for(data: np.ndarray, is_labels: bool = False, mode: str | None = None) -> Preset:
    """labels for label volumes; mip-grey for projection modes (mip, minip, xray); else
    mr-brain, a composite relative to the data's own range (works on any scale)."""
    if is_labels:
        return PRESETS["labels"]
    return PRESETS[default_preset(mode or "")]


# ---------------------------------------------------------------------------------------------
# Colour bar


def colorbar(frame: np.ndarray, tf: TransferFunction, scalar_range, *, label_values=None,
             colours: dict | None = None, title: str | None = None) -> np.ndarray:
    """A copy of the frame with a vertical colour bar on the right (opaque, with value labels).

    For a label transfer function pass label_values: one swatch per label instead of a ramp.
    frame: (h, w, 4) float premultiplied RGBA; the result has the same shape.
    """
    from PIL import Image, ImageDraw, ImageFont

    h, w = frame.shape[:2]
    lo, hi = tf.resolved_range(scalar_range)
    bar_w = max(8, w // 32)
    margin = max(4, h // 24)
    x1 = w - margin - max(40, w // 8)
    x0 = x1 - bar_w
    y0, y1 = margin + (14 if title else 0), h - margin
    if x0 < 0 or y1 - y0 < 16:
        raise ValueError(f"colorbar: the image ({w}x{h}) is too small for a colour bar")
    out = np.array(frame, dtype=np.float32, copy=True)
    # a dark backing panel (premultiplied), so the white labels read on any page background
    px0, py0 = max(0, x0 - 6), max(0, margin - 6)
    out[py0:min(h, y1 + 6), px0:w - max(0, margin - 6)] = (0.08, 0.08, 0.09, 0.85)
    font = ImageFont.load_default()
    text = Image.new("L", (w, h), 0)
    draw = ImageDraw.Draw(text)
    if label_values is not None:
        vals = [v for v in np.unique(label_values) if v != 0][:24]
        n = max(1, len(vals))
        cell = (y1 - y0) / n
        for k, v in enumerate(vals):
            r, g, b, _ = label_colour(int(v), colours)
            ya, yb = int(y0 + k * cell), int(y0 + (k + 1) * cell) - 1
            out[ya:yb, x0:x1] = (r, g, b, 1.0)
            draw.text((x1 + 3, (ya + yb) // 2 - 5), f"{int(v)}", fill=255, font=font)
    else:
        ys = np.arange(y0, y1)
        u = 1.0 - (ys - y0) / max(1, (y1 - y0 - 1))  # top = hi
        rgb, a = tf.eval(u)
        shown = rgb * (0.25 + 0.75 * np.clip(a / max(float(tf.opacity[:, 1].max()), 1e-6), 0, 1))[:, None]
        out[y0:y1, x0:x1, :3] = shown[:, None, :]
        out[y0:y1, x0:x1, 3] = 1.0
        for frac in (0.0, 0.5, 1.0):
            y = int(y0 + (1 - frac) * (y1 - y0 - 1))
            draw.text((x1 + 3, min(max(y - 5, 0), h - 11)), f"{lo + frac * (hi - lo):.4g}", fill=255, font=font)
    if title:
        draw.text((max(0, x0 - 10), margin - 2), title, fill=255, font=font)
    t = np.asarray(text, dtype=np.float32)[..., None] / 255.0
    out[..., :3] = out[..., :3] * (1 - t) + t
    out[..., 3:] = np.maximum(out[..., 3:], t)
    return out
