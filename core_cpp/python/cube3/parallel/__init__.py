"""Sort-last parallel volume rendering over MPI (mpi4py).

The volume is split into bricks by recursive bisection (bricking.py); each rank renders
its brick on the whole volume's sample lattice into a partial premultiplied RGBA image;
partial images are composited in visibility order by direct send (compositing.py).
"""
from .bricking import Brick, BrickTree, decompose

__all__ = ["Brick", "BrickTree", "decompose"]
