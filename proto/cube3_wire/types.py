"""The service's plain types: what cube3_wire.decode makes of a request and what
cube3_wire.encode turns into a reply. The server's host takes and returns these (and the
cube3 types inside them); only the servicers see protobuf."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

import cube3
from cube3 import vocabulary as voc


@dataclass(frozen=True)
class View:
    """Validated render parameters: keyword arguments for cube3.Device.render plus the encoding."""

    camera: cube3.Camera
    width: int
    height: int
    kwargs: dict
    format: str
    quality: int
    supersample: int = 1  # rays per pixel side: rendered at supersample x the size, box-filtered down

    def scaled(self, scale: float, quality: int) -> View:
        """The reduced frame rendered while the view changes."""
        w, h = max(1, round(self.width * scale)), max(1, round(self.height * scale))
        q = min(self.quality, quality) if self.format in voc.QUALITY_ENCODINGS else self.quality
        return View(self.camera, w, h, self.kwargs, self.format, q)

    def replace(self, **changes) -> View:
        return dataclasses.replace(self, **changes)


STAGES = {1: "interactive", 2: "full", 3: "supersampled"}  # FrameLevel.Stage


@dataclass(frozen=True)
class FrameLevel:
    """How a StreamFrames frame was reduced or refined (Frame.level)."""

    stage: int                  # 1 interactive, 2 full, 3 supersampled (FrameLevel.Stage)
    image_scale: float = 1.0
    sample_distance_scale: float = 1.0
    quality: int = 0            # JPEG (or H.264) quality; 0 for lossless encodings
    supersample: int = 1
    rung: int = 0               # the controller's rung (0 finest) ...
    rungs: int = 0              # ... of this many (0: no target frame rate)
    mesh_proxy: bool = False    # a mesh's interactive frame ray-cast from its level of detail

    @property
    def name(self) -> str:
        """A short label: 'interactive 0.71x sd 2 q 62', 'full', 'supersampled 2x'."""
        stage = STAGES.get(self.stage, f"stage {self.stage}")
        if self.stage == 1:
            q = f" q {self.quality}" if self.quality else ""
            lod = " grid" if self.mesh_proxy else ""
            return f"{stage}{lod} {self.image_scale:.2f}x sd {self.sample_distance_scale:g}{q}"
        return f"{stage} {self.supersample}x" if self.stage == 3 else stage


@dataclass(frozen=True)
class UploadSpec:
    """An UploadVolume header, checked: the volume's layout and what its bytes must add up to."""

    name: str
    shape: tuple[int, int, int]  # (nz, ny, nx), the array's shape
    dtype: np.dtype
    total_bytes: int
    crc32c: int | None  # None: not checked
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    scalar_range: tuple[float, float] | None  # None: the range of the data
    publish: bool = False                      # visible to every session, and kept after this one
    direction: tuple[float, ...] | None = None  # 9 numbers, row-major, unit columns (None: identity)
    patient_frame: str = ""                    # "RAS" or ""


@dataclass(frozen=True)
class MeshCells:
    """An unstructured grid as VTK holds it (MESH_FORMAT_ARRAYS), sizes not yet cross-checked."""

    points: np.ndarray        # (n, 3) float64
    cell_types: np.ndarray    # uint8 VTK cell types
    offsets: np.ndarray       # n_cells + 1 int64
    connectivity: np.ndarray  # int64 point ids
    scalars: np.ndarray       # one float64 per point
    nbytes: int               # the size of the message that carried them


@dataclass(frozen=True)
class MeshSpec:
    """An UploadMesh header, checked: a file's suffix and size, or the arrays themselves."""

    name: str
    suffix: str | None        # ".vtu" / ".vtk" for file bytes; None for arrays
    total_bytes: int
    crc32c: int | None        # None: not checked
    scalars: str | None       # the point array to use (None: the first)
    cells: MeshCells | None   # for arrays
    publish: bool = False


@dataclass(frozen=True)
class DatasetSummary:
    """What GetDataset / ListDatasets say of a dataset (DatasetInfo)."""

    name: str
    scalar_range: tuple[float, float]
    dims: tuple[int, int, int] | None = None  # (nx, ny, nz) of a volume
    dtype: np.dtype | None = None
    spacing: tuple[float, ...] = ()
    origin: tuple[float, ...] = ()
    time_series: bool = False
    recorded_steps: list[int] = field(default_factory=list)
    live_step: int = -1
    mesh: bool = False
    n_cells: int = 0
    n_points: int = 0
    bounds: tuple[float, ...] = ()
    private: bool = False  # seen only by the session that uploaded it
    direction: tuple[float, ...] = ()  # 9 numbers, row-major (empty: identity)
    patient_frame: str = ""
    producing: bool = False  # a time series with a producer streaming steps to it now


@dataclass
class Rendered:
    """An encoded frame as the render pool returns it."""

    data: bytes
    width: int
    height: int
    format: str
    quality: int
    version: int       # the volume version the device rendered (its snapshot at render time)
    render_ms: float
    encode_ms: float
