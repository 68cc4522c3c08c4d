"""
Unstructured meshes, visibility sort, projected tetrahedra
"""
from __future__ import annotations
import collections.abc
import cube3._core
import numpy
import numpy.typing
import typing
__all__: list[str] = ['Mesh', 'resample_to_grid', 'visibility_sort']
class Mesh:
    def __init__(self, points: typing.Annotated[numpy.typing.ArrayLike, numpy.float64], scalars: typing.Annotated[numpy.typing.ArrayLike, numpy.float64], types: typing.Annotated[numpy.typing.ArrayLike, numpy.uint8], offsets: typing.Annotated[numpy.typing.ArrayLike, numpy.int64], connectivity: typing.Annotated[numpy.typing.ArrayLike, numpy.int64]) -> None:
        ...
    def all_points(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    def all_scalars(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    def tet_offsets(self) -> numpy.typing.NDArray[numpy.int64]:
        ...
    def tets(self) -> numpy.typing.NDArray[numpy.int32]:
        """
        The split: (n_tets, 4) point ids into all_points()
        """
    @property
    def bounds(self) -> typing.Annotated[list[float], "FixedSize(6)"]:
        ...
    @property
    def ms_renumber(self) -> float:
        """
        Milliseconds the load spent choosing the numbering
        """
    @property
    def n_cells(self) -> int:
        ...
    @property
    def n_degenerate(self) -> int:
        ...
    @property
    def n_inverted(self) -> int:
        ...
    @property
    def n_points(self) -> int:
        ...
    @property
    def n_tets(self) -> int:
        ...
    @property
    def renumbered(self) -> bool:
        """
        Whether the cells and points are renumbered inside (along a space-filling curve)
        """
    @property
    def scalar_range(self) -> typing.Annotated[list[float], "FixedSize(2)"]:
        ...
def resample_to_grid(mesh: Mesh, dims: typing.Annotated[collections.abc.Sequence[typing.SupportsInt | typing.SupportsIndex], "FixedSize(3)"], origin: tuple[float, float, float], spacing: tuple[float, float, float], outside: typing.SupportsFloat | typing.SupportsIndex, threads: typing.SupportsInt | typing.SupportsIndex = 0) -> numpy.typing.NDArray[numpy.float32]:
    """
    The field at origin + spacing * (i, j, k) for i < dims[0], j < dims[1], k < dims[2] as a (nz, ny, nx) float32 array, `outside` where no cell holds the point
    """
def visibility_sort(device: cube3._core.Device, mesh: Mesh, camera: cube3._core.Camera, method: str = 'auto') -> tuple[numpy.typing.NDArray[numpy.int64], dict]:
    """
    Device.sort_cells with the sort's statistics: (ids, stats)
    """
