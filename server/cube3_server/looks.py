"""Presets named on the wire, resolved against the data they draw.

A client names a preset of cube3.presets (`TransferFunction.preset`); the server resolves it
against the dataset's current state exactly as `cube3 render` resolves it against a file: its
range, its percentiles, its label values (a label volume gets the 2D label table, which the
wire itself does not carry). One resolution per (volume state, preset, range), kept while the
volume keeps that state: steering a stream re-renders with the same function for free.
"""
from __future__ import annotations

import collections
import threading
import weakref

import numpy as np

import cube3
from cube3.mesh import Mesh
from cube3.presets import PresetRef, get

_NO_DATA = np.zeros(1, np.float32)


def _data_of(target) -> np.ndarray:
    """The values a preset looks at: a device volume's committed state (a copy), a mesh's point
    scalars; for an MPI group's volume (no voxels on this host), samples spanning its range."""
    if isinstance(target, cube3.Volume):
        return target.to_numpy()
    if isinstance(target, Mesh):
        return target.scalars
    lo, hi = (float(v) for v in target.scalar_range)
    return np.linspace(lo, hi if hi > lo else lo + 1.0, 201, dtype=np.float32)


class PresetResolver:
    def __init__(self, size: int = 64):
        self._size = size
        self._lock = threading.Lock()
        self._cache: collections.OrderedDict = collections.OrderedDict()

    def resolve(self, target, ref: PresetRef) -> cube3.TransferFunction:
        extent = None
        if isinstance(target, Mesh):
            ref = ref.for_mesh()
            b = target.bounds
            extent = float(np.linalg.norm([b[1] - b[0], b[3] - b[2], b[5] - b[4]])) or 1.0
        if not get(ref.name).uses_data:  # fixed points: no copy of the volume, one entry for all
            return ref.resolve(_NO_DATA)
        key = (id(target), int(getattr(target, "version", 0)), ref)
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None and hit[0]() is target:
                self._cache.move_to_end(key)
                return hit[1]
        spacing = getattr(target, "spacing", (1.0, 1.0, 1.0))
        tf = ref.resolve(_data_of(target), spacing=spacing, extent=extent)
        with self._lock:
            self._cache[key] = (weakref.ref(target), tf)
            while len(self._cache) > self._size:
                self._cache.popitem(last=False)
        return tf

    def kwargs(self, target, kwargs: dict) -> dict:
        """Render keyword arguments with a named preset replaced by its transfer function."""
        tf = kwargs.get("transfer_function")
        if isinstance(tf, PresetRef):
            return {**kwargs, "transfer_function": self.resolve(target, tf)}
        return kwargs
