"""Recording of time series as OME-Zarr (NGFF 0.5 on zarr v3), one chunk per time step.

Layout of <record_dir>/<dataset>.ome.zarr:
  zarr.json          group; attributes "ome" (multiscales with axes t, c, z, y, x and the
                     voxel spacing/origin as scale/translation) and "cube3" (scalar range)
  0/                 array (T, 1, nz, ny, nx), chunks (1, 1, nz, ny, nx), uncompressed or
                     Blosc LZ4 with or without byte shuffle (COMPRESSIONS; see choose_compression)
  cube3_steps.json   the manifest: the steps that are complete and durable

A step is acknowledged only after its chunk file is fsynced and the manifest that lists
it has replaced the previous one atomically (write, fsync, rename, fsync the folder). A
step cut short by a crash is never in the manifest, so a reopened recording holds exactly
the acknowledged steps. OME-Zarr is written with the `zarr` package directly: the
`ome-zarr` package would add dask and friends for the metadata we write here in 20 lines.
"""
from __future__ import annotations

import errno
import json
import os
import threading
from pathlib import Path
from typing import Literal

import numpy as np

MANIFEST = "cube3_steps.json"
SUFFIX = ".ome.zarr"

# How steps are stored. "lz4": Blosc LZ4, level 1, byte shuffle (~0.3 s/GB of one core): a
# volume with background around its object shrinks (the simulated heart 15x), so the disk
# (a durable 350-630 MB/s here) stops being the limit of ingest, and the shuffle lets noisy
# 12-16 bit data shrink too. "lz4-noshuffle": the same without the shuffle, half the CPU where
# the background is exact zeros. Noise does not shrink and costs ~1 s/GB for nothing: "auto"
# compresses a sample of the series' first step both ways and takes the cheaper where it keeps
# 90 % of the better ratio, and compresses only if that ratio is at least AUTO_MIN_RATIO.
COMPRESSIONS = ("auto", "lz4", "lz4-noshuffle", "none")
# compression -> zarr BloscCodec's shuffle
SHUFFLE: dict[str, Literal["shuffle", "noshuffle"]] = {"lz4": "shuffle", "lz4-noshuffle": "noshuffle"}
AUTO_MIN_RATIO = 2.0
AUTO_SAMPLE_BYTES = 4 << 20


def _blosc(compression: str):
    """The numcodecs Blosc that writes chunks of a `compression` array as its zarr BloscCodec reads them."""
    from numcodecs import Blosc

    shuffle = {"shuffle": Blosc.SHUFFLE, "noshuffle": Blosc.NOSHUFFLE}[SHUFFLE[compression]]
    return Blosc(cname="lz4", clevel=1, shuffle=shuffle)


def choose_compression(mode: str, first_step: np.ndarray) -> str:
    """How a series whose first step is first_step is stored: mode itself unless 'auto'. 'auto'
    compresses a few evenly spaced whole cross-sections (about AUTO_SAMPLE_BYTES, so slabs of
    background and of object weigh as in the volume)."""
    if mode not in COMPRESSIONS:
        raise ValueError(f"record compression {mode!r} is not one of {', '.join(COMPRESSIONS)}")
    if mode != "auto":
        return mode
    a = np.ascontiguousarray(first_step)
    if a.ndim < 1 or a.size == 0:
        return "none"
    per = max(1, a[0].nbytes) if a.ndim > 1 else a.nbytes
    k = int(min(a.shape[0], max(1, AUTO_SAMPLE_BYTES // per)))
    sample = np.ascontiguousarray(a[np.linspace(0, a.shape[0] - 1, k).astype(np.intp)])
    ratio = {c: sample.nbytes / max(1, len(_blosc(c).encode(sample))) for c in ("lz4", "lz4-noshuffle")}
    best = "lz4-noshuffle" if ratio["lz4-noshuffle"] >= 0.9 * ratio["lz4"] else "lz4"
    return best if ratio[best] >= AUTO_MIN_RATIO else "none"


def _fsync_path(path: Path, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


ALIGN = 4096                 # O_DIRECT alignment of buffer address, file offset and length
DIRECT_PIECE = 8 << 20       # bytes per O_DIRECT write call


def aligned_empty(shape, dtype) -> np.ndarray:
    """An uninitialised array whose data starts on an ALIGN boundary (O_DIRECT can write it)."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape)) * dtype.itemsize
    raw = np.empty(n + ALIGN, np.uint8)
    off = (-raw.ctypes.data) % ALIGN
    return raw[off:off + n].view(dtype).reshape(shape)


def _write_direct(path: Path, arr: np.ndarray, data: memoryview) -> bool:
    """Write `data` to a new file with O_DIRECT and fsync it; False (nothing written) where
    O_DIRECT does not apply: an unaligned buffer or length, or a file system without it
    (tmpfs). O_DIRECT moves the bytes from our buffer to the disk without first copying them
    into the page cache: that copy was the largest single cost of ingest (perf: 28% of the
    server's CPU at 256^3). Durability is the same: fsync, then rename."""
    flag = getattr(os, "O_DIRECT", 0)
    if not flag or arr.ctypes.data % ALIGN or data.nbytes % ALIGN or data.nbytes == 0:
        return False
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | flag, 0o644)
    except OSError:
        return False
    try:
        off = 0
        while off < data.nbytes:
            off += os.write(fd, data[off:off + DIRECT_PIECE])
        os.fsync(fd)
        return True
    except OSError as exc:
        if exc.errno != errno.EINVAL or off:
            raise  # a real write error (a full disk): the caller reports it
        return False  # the file system refused O_DIRECT writes
    finally:
        os.close(fd)


class Recorder:
    def __init__(self, path: Path, group, array, steps: list[int]):
        self.path = Path(path)
        self._group = group
        # Every step gets its chunk file, also one equal to the fill value (an all-zero step):
        # zarr skips such chunks by default, and write() fsyncs the chunk it wrote.
        self._array = array.with_config({"write_empty_chunks": True})
        self.compression = "none"
        if array.compressors:  # a BloscCodec; its shuffle is an enum whose value is SHUFFLE's name
            shuffle = getattr(array.compressors[0].shuffle, "value", array.compressors[0].shuffle)
            self.compression = {v: k for k, v in SHUFFLE.items()}[shuffle]
        self._codec = _blosc(self.compression) if array.compressors else None
        self._steps = sorted(steps)
        self._set = set(self._steps)
        self._lock = threading.Lock()
        attrs = dict(group.attrs)["cube3"]
        self.scalar_range = tuple(attrs["scalar_range"])
        self.spacing = tuple(attrs["spacing"])
        self.origin = tuple(attrs["origin"])
        self.direction = tuple(attrs["direction"]) if attrs.get("direction") else None
        self.patient_frame = str(attrs.get("patient_frame", ""))

    @property
    def name(self) -> str:
        return self.path.name[: -len(SUFFIX)]

    @property
    def shape(self) -> tuple:
        return tuple(self._array.shape[2:])

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self._array.dtype)

    @classmethod
    def create(cls, path: Path, shape, dtype, spacing, origin, scalar_range, compression: str = "none",
               direction=None, patient_frame: str = "") -> Recorder:
        """A new, empty recording. compression: one of COMPRESSIONS but 'auto' (choose_compression
        decides that)."""
        import zarr
        from zarr.codecs import BloscCodec

        if compression not in COMPRESSIONS[1:]:
            raise ValueError(f"record compression {compression!r} must be one of {', '.join(COMPRESSIONS[1:])} here")

        nz, ny, nx = shape
        sx, sy, sz = spacing
        ox, oy, oz = origin
        ome = {"version": "0.5", "multiscales": [{
            "name": Path(path).name[: -len(SUFFIX)],
            "axes": [{"name": "t", "type": "time"}, {"name": "c", "type": "channel"},
                     {"name": "z", "type": "space"}, {"name": "y", "type": "space"}, {"name": "x", "type": "space"}],
            "datasets": [{"path": "0", "coordinateTransformations": [
                {"type": "scale", "scale": [1.0, 1.0, sz, sy, sx]},
                {"type": "translation", "translation": [0.0, 0.0, oz, oy, ox]}]}]}]}
        # (OME-Zarr 0.5 has no rotation; cube3's own attributes keep the direction matrix, row-major.)
        cube3 = {"scalar_range": list(scalar_range), "spacing": list(spacing), "origin": list(origin),
                 "direction": list(direction) if direction is not None else [], "patient_frame": patient_frame}
        group = zarr.create_group(store=str(path), zarr_format=3, overwrite=True,
                                  attributes={"ome": ome, "cube3": cube3})
        array = group.create_array("0", shape=(0, 1, nz, ny, nx), chunks=(1, 1, nz, ny, nx),
                                   dtype=np.dtype(dtype).newbyteorder("<"), fill_value=0,
                                   compressors=None if compression == "none" else [
                                       BloscCodec(cname="lz4", clevel=1, shuffle=SHUFFLE[compression])],
                                   dimension_names=["t", "c", "z", "y", "x"])
        rec = cls(path, group, array, [])
        rec._write_manifest()
        return rec

    @classmethod
    def open(cls, path: Path) -> Recorder:
        import zarr

        group = zarr.open_group(str(path), mode="r+")
        manifest = json.loads((Path(path) / MANIFEST).read_text())
        return cls(path, group, group["0"], [int(s) for s in manifest["steps"]])

    def steps(self) -> list[int]:
        with self._lock:
            return list(self._steps)

    def has(self, step: int) -> bool:
        return int(step) in self._set

    def next_step(self) -> int:
        with self._lock:
            return self._steps[-1] + 1 if self._steps else 0

    def describe_steps(self) -> str:
        s = self.steps()
        if not s:
            return "none"
        return f"{len(s)} steps, {s[0]}..{s[-1]}"

    def write(self, step: int, data: np.ndarray) -> None:
        """Store a complete step durably (blocking; call from a worker thread)."""
        step = int(step)
        with self._lock:
            if step in self._set:
                raise ValueError(f"step {step} is already recorded in {self.path}")
            if self._array.shape[0] <= step:
                self._array.resize((step + 1,) + tuple(self._array.shape[1:]))
                _fsync_path(self.path / "0" / "zarr.json")
            self._write_chunk(step, data)
            self._steps = sorted(self._steps + [step])
            self._set.add(step)
            self._write_manifest()

    def _chunk_path(self, step: int) -> Path:
        return self.path / "0" / "c" / str(step) / "0" / "0" / "0" / "0"

    def _write_chunk(self, step: int, data: np.ndarray) -> None:
        """The step's chunk, as zarr's codecs store it (little-endian C order, then the Blosc
        frame where the array is compressed), written straight to a file: zarr-python's write
        path costs ~8x the disk time for a 32 MB chunk. Written to a temporary name, fsynced,
        then renamed, so a crash leaves either no chunk or a whole one.
        tests/test_acquisition_recording.py reads it back through zarr."""
        arr = np.ascontiguousarray(data, dtype=self.dtype)
        if arr.shape != self.shape:
            raise ValueError(f"step {step}: shape {arr.shape} differs from the recording's {self.shape}")
        path = self._chunk_path(step)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".partial")
        if self._codec is not None:
            payload = memoryview(self._codec.encode(arr)).cast("B")  # releases the GIL
        else:
            payload = arr.data.cast("B")
        if self._codec is not None or not _write_direct(tmp, arr, payload):
            with open(tmp, "wb") as f:
                f.write(payload)
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_path(path.parent, directory=True)

    def _write_manifest(self) -> None:
        tmp = self.path / (MANIFEST + ".tmp")
        with open(tmp, "w") as f:
            json.dump({"steps": self._steps}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path / MANIFEST)
        _fsync_path(self.path, directory=True)

    def delete(self) -> None:
        """Remove the recording from disk (DeleteDataset): the manifest first, so a crash halfway
        leaves a folder find_recordings no longer reopens."""
        import shutil

        with self._lock:
            (self.path / MANIFEST).unlink(missing_ok=True)
            shutil.rmtree(self.path, ignore_errors=True)

    def read(self, step: int) -> np.ndarray:
        if not self.has(step):
            raise KeyError(f"step {step} is not recorded in {self.path}")
        return np.ascontiguousarray(self._array[int(step), 0])


def recording_path(record_dir: Path, dataset: str) -> Path:
    return Path(record_dir) / f"{dataset}{SUFFIX}"


def find_recordings(record_dir: Path) -> list[Path]:
    return sorted(p for p in Path(record_dir).glob(f"*{SUFFIX}") if (p / MANIFEST).is_file())
