"""
Cube-3 pipeline units, for tests
"""
from __future__ import annotations
import numpy
import numpy.typing
import typing
__all__: list[str] = ['TRILIN_LUT_BYTES', 'bus_channel_map', 'cfb_module', 'cone_project', 'count_parallel_frame', 'discrete_ray', 'trilin']
def bus_channel_map(n: typing.SupportsInt | typing.SupportsIndex, m: typing.SupportsInt | typing.SupportsIndex, beam_length: typing.SupportsInt | typing.SupportsIndex, k0: typing.SupportsInt | typing.SupportsIndex, dest_offset: typing.SupportsInt | typing.SupportsIndex) -> tuple[numpy.typing.NDArray[numpy.int32], numpy.typing.NDArray[numpy.int32], bool]:
    """
    (src, dst, conflict_free): modules per [time slice, channel], -1 idle
    """
def cfb_module(x: typing.SupportsInt | typing.SupportsIndex, y: typing.SupportsInt | typing.SupportsIndex, z: typing.SupportsInt | typing.SupportsIndex, n: typing.SupportsInt | typing.SupportsIndex) -> int:
    ...
def cone_project(op: str, rgba: typing.Annotated[numpy.typing.ArrayLike, numpy.float32], values: typing.Annotated[numpy.typing.ArrayLike, numpy.int32], valid: typing.Annotated[numpy.typing.ArrayLike, numpy.bool], opaque: typing.Annotated[numpy.typing.ArrayLike, numpy.bool], leaves: typing.SupportsInt | typing.SupportsIndex, start: typing.SupportsInt | typing.SupportsIndex, w: typing.SupportsFloat | typing.SupportsIndex = 1.0) -> tuple[tuple[float, float, float, float], int, bool, bool]:
    """
    One ray through the folded binary cone: ((r, g, b, a), value, valid, opaque)
    """
def count_parallel_frame(nx: typing.SupportsInt | typing.SupportsIndex, ny: typing.SupportsInt | typing.SupportsIndex, nz: typing.SupportsInt | typing.SupportsIndex, direction: tuple[float, float, float], m: typing.SupportsInt | typing.SupportsIndex = 16) -> dict:
    """
    Fast Bus load of one parallel frame, counted from the view's beam lists and bus maps
    """
def discrete_ray(p0: tuple[float, float, float], p1: tuple[float, float, float]) -> list[typing.Annotated[list[int], "FixedSize(3)"]]:
    """
    26-connected voxels of the ray from p0 to p1 (3D Bresenham, non-integer end points)
    """
def trilin(cubes: typing.Annotated[numpy.typing.ArrayLike, numpy.uint16], fracs: typing.Annotated[numpy.typing.ArrayLike, numpy.int32]) -> numpy.typing.NDArray[numpy.uint16]:
    """
    TRILIN (16-bit words, 7-bit fractions, LUT of partial products)
    """
TRILIN_LUT_BYTES: int = 65536
