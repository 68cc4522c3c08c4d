"""`cube3 render FILE --mpi N`: the same frame as the embedded device, rendered by N ranks.

The launcher resolves everything that makes the picture (camera, transfer function and its
range, mode, shading) exactly as the single-process path does and hands it to
`mpirun -n N python -m cube3.parallel.mpi_render` as a JSON spec. Ranks read only their
brick: straight from the file for .npy and raw uint8/uint16/float32 little-endian files
(memory-mapped), otherwise from a temporary .npy of the loaded step.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np

from .. import orientation
from ..device import Shading
from .mpi_render import run_mpirun

DIRECT_RAW = ("uint8", "uint16", "float32")


def render_file_mpi(nranks: int, vf, step: int, volume, camera, width: int, height: int, *, mode: str,
                    transfer_function, shading, raw=None) -> np.ndarray:
    tf = transfer_function
    if tf.table2d is not None:
        raise ValueError("--mpi: 2D transfer-function tables are not supported over MPI yet")
    if isinstance(shading, Shading):
        shading = {k: getattr(shading, k) for k in ("ambient", "diffuse", "specular", "specular_power")}
    origin, mirrored, shear = volume.origin, False, None
    if volume.oriented:  # the ranks render in the volume's own frame, as the device does (cube3.orientation)
        camera, mirrored = orientation.camera_in_volume_frame(camera, volume.direction)
        origin = orientation.grid_origin(origin, volume.direction)
        _, r = orientation.rigid_and_shear(volume.direction)
        shear = None if r is None else r.reshape(9).tolist()
    spec = {"camera": {k: getattr(camera, k) for k in ("position", "focal_point", "view_up", "view_angle",
                                                         "parallel_projection", "parallel_scale")},
            "transfer_function": {"color": tf.color.tolist(), "opacity": tf.opacity.tolist(), "range": tf.range},
            "scalar_range": list(volume.scalar_range), "mode": mode, "width": int(width), "height": int(height),
            "shading": shading, "spacing": list(volume.spacing), "origin": list(origin)}
    if shear is not None:  # a sheared grid: the bricks' origins are in its grid frame (render_brick)
        spec["shear"] = shear
    with tempfile.TemporaryDirectory(prefix="cube3-mpi-") as tmp:
        extra: list[str] = []
        src = os.fspath(vf.path)
        if vf.n_steps == 1 and src.endswith(".npy"):
            pass
        elif vf.n_steps == 1 and raw is not None and raw.dtype in DIRECT_RAW and raw.byte_order == "little":
            nx, ny, nz = raw.dims
            extra = ["--dims", str(nx), str(ny), str(nz), "--dtype", raw.dtype, "--offset", str(raw.offset)]
        else:
            src = os.path.join(tmp, "step.npy")
            np.save(src, vf.step(step))
        out = os.path.join(tmp, "frame.npy")
        run_mpirun(nranks, src, out, spec, extra_args=extra)
        img = np.load(out)
        return orientation.mirror(img) if mirrored else img
