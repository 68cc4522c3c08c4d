"""
Cube-3 device: the C++ volume pipeline and mesh renderer (private; use the cube3 package)
"""
from __future__ import annotations
import collections.abc
import numpy
import numpy.typing
import typing
import typing_extensions
from . import units
from . import mesh
__all__: list[str] = ['Box', 'Camera', 'CancelToken', 'ClipPlane', 'Device', 'Gradient', 'Mode', 'RenderCancelled', 'RenderParams', 'RenderRequest', 'Shading', 'TransferFunction', 'Volume', 'copy_crc32c', 'crc32c', 'encode_png_premultiplied', 'encode_png_rgba8', 'mesh', 'mode_from_name', 'units']
class Camera:
    focal_point: tuple[float, float, float]
    parallel_projection: bool
    position: tuple[float, float, float]
    view_up: tuple[float, float, float]
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        ...
    @property
    def parallel_scale(self) -> float:
        ...
    @parallel_scale.setter
    def parallel_scale(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def view_angle(self) -> float:
        ...
    @view_angle.setter
    def view_angle(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class Mode:
    """
    Members:
    
      composite
    
      mip
    
      minip
    
      xray
    
      depth_cue
    
      first_opaque
    """
    __members__: typing.ClassVar[dict[str, Mode]]
    composite: typing.ClassVar[Mode]
    depth_cue: typing.ClassVar[Mode]
    first_opaque: typing.ClassVar[Mode]
    minip: typing.ClassVar[Mode]
    mip: typing.ClassVar[Mode]
    xray: typing.ClassVar[Mode]
    @typing.overload
    def __eq__(self, other: Mode) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: Mode) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class Gradient:
    """
    Members:
    
      n6
    
      n10
    
      n26
    """
    __members__: typing.ClassVar[dict[str, Gradient]]
    n10: typing.ClassVar[Gradient]
    n26: typing.ClassVar[Gradient]
    n6: typing.ClassVar[Gradient]
    @typing.overload
    def __eq__(self, other: Gradient) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: Gradient) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class Shading:
    enabled: bool
    def __init__(self) -> None:
        ...
    @property
    def ambient(self) -> float:
        ...
    @ambient.setter
    def ambient(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def diffuse(self) -> float:
        ...
    @diffuse.setter
    def diffuse(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def specular(self) -> float:
        ...
    @specular.setter
    def specular(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def specular_power(self) -> float:
        ...
    @specular_power.setter
    def specular_power(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class ClipPlane:
    normal: tuple[float, float, float]
    origin: tuple[float, float, float]
    def __init__(self, arg0: tuple[float, float, float], arg1: tuple[float, float, float]) -> None:
        ...
class TransferFunction:
    def __init__(self) -> None:
        ...
    def eval_color(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> typing.Annotated[list[float], "FixedSize(3)"]:
        ...
    def eval_opacity(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> float:
        ...
    def validate(self) -> None:
        ...
    @property
    def color(self) -> list[typing.Annotated[list[float], "FixedSize(4)"]]:
        ...
    @color.setter
    def color(self, arg0: collections.abc.Sequence[typing.Annotated[collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], "FixedSize(4)"]]) -> None:
        ...
    @property
    def gradient_max(self) -> float:
        ...
    @gradient_max.setter
    def gradient_max(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def opacity(self) -> list[typing.Annotated[list[float], "FixedSize(2)"]]:
        ...
    @opacity.setter
    def opacity(self, arg0: collections.abc.Sequence[typing.Annotated[collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], "FixedSize(2)"]]) -> None:
        ...
    @property
    def range_hi(self) -> float:
        ...
    @range_hi.setter
    def range_hi(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def range_lo(self) -> float:
        ...
    @range_lo.setter
    def range_lo(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def table2d(self) -> list[float]:
        ...
    @table2d.setter
    def table2d(self, arg0: collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex]) -> None:
        ...
    @property
    def table2d_ng(self) -> int:
        ...
    @table2d_ng.setter
    def table2d_ng(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def table2d_nv(self) -> int:
        ...
    @table2d_nv.setter
    def table2d_nv(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class RenderParams:
    gradient: Gradient
    lattice: bool
    lattice_hi: tuple[float, float, float]
    lattice_lo: tuple[float, float, float]
    mode: Mode
    output_extremum: bool
    region_hi: tuple[float, float, float]
    region_lo: tuple[float, float, float]
    shading: Shading
    tf: TransferFunction
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        ...
    @property
    def clip_planes(self) -> list[ClipPlane]:
        ...
    @clip_planes.setter
    def clip_planes(self, arg0: collections.abc.Sequence[ClipPlane]) -> None:
        ...
    @property
    def depth_cue_weight(self) -> float:
        ...
    @depth_cue_weight.setter
    def depth_cue_weight(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def opaque_threshold(self) -> float:
        ...
    @opaque_threshold.setter
    def opaque_threshold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sample_distance(self) -> float:
        ...
    @sample_distance.setter
    def sample_distance(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def unshear(self) -> typing.Annotated[list[float], "FixedSize(9)"]:
        """
        9 numbers, row-major: world -> the volume's grid frame (identity unless its axes are sheared)
        """
    @unshear.setter
    def unshear(self, arg1: typing.Annotated[collections.abc.Sequence[typing.SupportsFloat | typing.SupportsIndex], "FixedSize(9)"]) -> None:
        ...
class Box:
    @property
    def x0(self) -> int:
        ...
    @property
    def x1(self) -> int:
        ...
    @property
    def y0(self) -> int:
        ...
    @property
    def y1(self) -> int:
        ...
    @property
    def z0(self) -> int:
        ...
    @property
    def z1(self) -> int:
        ...
class Volume:
    def __init__(self, data: numpy.ndarray, spacing: tuple[float, float, float], origin: tuple[float, float, float]) -> None:
        ...
    def commit(self) -> None:
        ...
    def commit_buffer(self, arg0: numpy.ndarray) -> None:
        ...
    def has_pending_writes(self) -> bool:
        ...
    def take_buffer(self) -> numpy.ndarray:
        ...
    def to_numpy(self) -> numpy.ndarray:
        ...
    def write(self, arg0: numpy.ndarray) -> None:
        ...
    def write_brick(self, arg0: typing.SupportsInt | typing.SupportsIndex, arg1: typing.SupportsInt | typing.SupportsIndex, arg2: typing.SupportsInt | typing.SupportsIndex, arg3: numpy.ndarray) -> None:
        ...
    def write_slab(self, arg0: typing.SupportsInt | typing.SupportsIndex, arg1: numpy.ndarray) -> None:
        ...
    @property
    def dirty(self) -> list[Box]:
        ...
    @property
    def dtype(self) -> str:
        ...
    @property
    def origin(self) -> tuple[float, float, float]:
        ...
    @property
    def shape(self) -> tuple[int, int, int]:
        ...
    @property
    def spacing(self) -> tuple[float, float, float]:
        ...
    @property
    def version(self) -> int:
        ...
class RenderRequest:
    camera: Camera
    params: RenderParams
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        ...
    @property
    def height(self) -> int:
        ...
    @height.setter
    def height(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def width(self) -> int:
        ...
    @width.setter
    def width(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class CancelToken:
    def __init__(self) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def cancel(self) -> None:
        """
        Ask the render using this token to stop (thread-safe).
        """
    @property
    def cancelled(self) -> bool:
        ...
class RenderCancelled(Exception):
    pass
class Device:
    def __init__(self, engine: str = 'fast', threads: typing.SupportsInt | typing.SupportsIndex = 0) -> None:
        ...
    def mesh_stats(self) -> dict:
        """
        Statistics of the last mesh sort and render: {'sort': ..., 'render': ...}
        """
    def render(self, volume: Volume, request: RenderRequest, cancel: CancelToken | None = None) -> numpy.typing.NDArray[numpy.float32]:
        ...
    def render_mesh(self, mesh: mesh.Mesh, camera: Camera, width: typing.SupportsInt | typing.SupportsIndex, height: typing.SupportsInt | typing.SupportsIndex, tf: TransferFunction, order: typing.Annotated[numpy.typing.ArrayLike, numpy.int64] | None = None) -> numpy.typing.NDArray[numpy.float32]:
        """
        Image (h, w, 4) premultiplied RGBA of the cells in order (back to front), sorted first without one
        """
    def sort_cells(self, mesh: mesh.Mesh, camera: Camera, method: str = 'auto') -> numpy.typing.NDArray[numpy.int64]:
        """
        Cell ids back to front (method: auto, nns or adjacency)
        """
    def stats(self) -> dict[str, float]:
        ...
    @property
    def engine(self) -> str:
        ...
    @property
    def threads(self) -> int:
        ...
def copy_crc32c(dst: typing_extensions.Buffer, src: typing_extensions.Buffer) -> int:
    """
    Copy src into dst (same byte count) and return the CRC-32C of the bytes, reading src once; the GIL is released.
    """
def crc32c(data: typing_extensions.Buffer, crc: typing.SupportsInt | typing.SupportsIndex = 0) -> int:
    """
    CRC-32C of a bytes-like object, continuing from crc (as google_crc32c.extend).
    """
def encode_png_premultiplied(frame: typing.Annotated[numpy.typing.ArrayLike, numpy.float32], level: typing.SupportsInt | typing.SupportsIndex = 1) -> bytes:
    """
    PNG (8-bit straight alpha, Up filter, libdeflate) of an (h, w, 4) premultiplied float RGBA frame
    """
def encode_png_rgba8(rgba: typing.Annotated[numpy.typing.ArrayLike, numpy.uint8], level: typing.SupportsInt | typing.SupportsIndex = 1) -> bytes:
    """
    PNG (Up filter, libdeflate) of an (h, w, 4) uint8 straight-alpha RGBA image, stored as it is
    """
def mode_from_name(arg0: str) -> Mode:
    ...
