"""Acquisition: time steps streamed in, assembled, recorded, committed and acknowledged.

Three stages joined by bounded queues, so memory stays at a few steps whatever the
producer and the viewers do:
  receive  slabs -> a step buffer; a step is complete when its slabs cover 0..nz;
           a partial step is discarded when the next step starts or the stream ends
  store    record the step durably (recorder.py) and, at the same time, write it to the
           device volume's back buffer and commit it (double-buffered CFB): it becomes
           visible at once and whole; with BLOCK, wait for the reading viewers' frames
  ack      a StepAck per stored step, in order
When the store stage falls behind, the receive stage stops reading and gRPC flow control
holds the producer back.
"""
from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np

from cube3.checksum import copy_crc32c
from cube3_wire import decode as P, encode as E
from cube3_wire.types import DatasetSummary
from cube3_wire.v1 import acquisition_pb2 as apb

from .datasets import Dataset
from .edge import first_message
from .errors import AlreadyExists, FailedPrecondition, InvalidArgument
from .recorder import Recorder, aligned_empty, choose_compression, find_recordings, recording_path

log = logging.getLogger("cube3.acquisition")
_END = object()


def reopen_recordings(record_dir, loader) -> list[Dataset]:
    """The recorded series of a previous run, each showing its last step."""
    out = []
    for path in find_recordings(record_dir):
        try:
            rec = Recorder.open(path)
            steps = rec.steps()
            data = rec.read(steps[-1]) if steps else np.zeros(rec.shape, rec.dtype)
            vol = loader.load_volume(data, rec.spacing, rec.origin, rec.scalar_range, direction=rec.direction)
            out.append(Dataset(rec.name, vol, time_series=True, step=steps[-1] if steps else -1, recorder=rec,
                               patient_frame=rec.patient_frame))
        except Exception as exc:  # one damaged recording must not stop the server
            log.error("cannot reopen recording %s: %s", path, exc)
    return out


class Ingest:
    def __init__(self, host, request_iterator):
        self.host = host
        self._requests = request_iterator
        self.discarded = 0
        self.ds: Dataset | None = None
        self._free: list[np.ndarray] = []  # step buffers to reuse (receive takes, store gives back)

    async def run(self):
        it, start = await first_message(self._requests, "msg", "start", "Acquire")
        self._configure(start)
        self.ds = self.host.datasets.find(self.name)
        if self.ds is not None:
            self._check_append(self.ds, start.append)
        next_step = self.ds.recorder.next_step() if self.ds is not None else 0
        self.next_step = next_step
        self.host.sessions.stream_started(self.session)
        self._producing(True)
        store_q: asyncio.Queue = asyncio.Queue(maxsize=1)
        out_q: asyncio.Queue = asyncio.Queue()
        loop = asyncio.get_running_loop()
        recv = loop.create_task(self._receive(it, store_q))
        store = loop.create_task(self._store(store_q, out_q))
        try:
            summary = self.ds.info() if self.ds is not None else self._new_series()
            ready = apb.AcquireReady(dataset=E.dataset_info(summary), next_step=next_step,
                                     recording=str(recording_path(self.host.record_dir, self.name).resolve()),
                                     recording_temporary=self.host.record_temporary)
            yield apb.AcquireResponse(ready=ready)
            while True:
                item = await out_q.get()
                if item is _END:
                    break
                if isinstance(item, BaseException):
                    raise item
                yield apb.AcquireResponse(ack=item)
        finally:
            recv.cancel()
            store.cancel()
            self._producing(False)
            self.host.sessions.stream_ended(self.session)

    # ------------------------------------------------------------ setup
    def _configure(self, st: apb.AcquireStart) -> None:
        self.session = self.host.session(st.session_id)
        self.name = P.dataset_name("start.dataset", st.dataset)
        self.shape, self.dtype, self.nbytes = P.shape_of("start.dims", st.dims, st.dtype, "start.dtype")
        self.spacing = P.vec3("start.spacing", st.spacing, (1.0, 1.0, 1.0))
        if min(self.spacing) <= 0:
            raise InvalidArgument(f"start.spacing = {self.spacing} must be positive")
        self.origin = P.vec3("start.origin", st.origin, (0.0, 0.0, 0.0))
        self.direction = P.direction(st.direction, "start.direction")
        self.patient_frame = P.patient_frame(st.patient_frame, "start.patient_frame")
        self.policy = P.enum_value("start.back_pressure", st.back_pressure,
                                   {apb.BACK_PRESSURE_UNSPECIFIED: "drop_oldest", apb.DROP_OLDEST: "drop_oldest",
                                    apb.BLOCK: "block"}, apb.BackPressure)
        self.block_timeout = st.block_timeout_s or 2.0
        if not (math.isfinite(self.block_timeout) and 0 < self.block_timeout <= 600):
            raise InvalidArgument(f"start.block_timeout_s = {st.block_timeout_s} must be in [0, 600]")
        self.scalar_range = P.scalar_range(st, "start")
        self.section_bytes = self.shape[1] * self.shape[2] * self.dtype.itemsize

    def _new_series(self) -> DatasetSummary:
        """What AcquireReady says of a series this stream creates: its shape, no steps yet."""
        nz, ny, nx = self.shape
        return DatasetSummary(self.name, self.scalar_range or (0.0, 0.0), dims=(nx, ny, nz), dtype=self.dtype,
                              spacing=self.spacing, origin=self.origin, time_series=True, producing=True,
                              direction=self.direction or (), patient_frame=self.patient_frame)

    def _check_append(self, ds: Dataset, append: bool) -> None:
        if not ds.time_series or ds.recorder is None:
            raise FailedPrecondition(f"dataset {ds.name!r} exists and is not a time series")
        if not append:
            steps = ds.recorder.steps()
            last = f"last step {steps[-1]}" if steps else "no steps yet"
            raise AlreadyExists(f"time series {ds.name!r} exists ({last}); set start.append to add steps after "
                                "it (cube3 scan --append), or pick another dataset name")
        if ds.volume.shape != self.shape or ds.volume.dtype != self.dtype:
            (dz, dy, dx), (sz, sy, sx) = ds.volume.shape, self.shape
            raise FailedPrecondition(f"dataset {ds.name!r} is dims (nx, ny, nz) = ({dx}, {dy}, {dz}) "
                                     f"{ds.volume.dtype}; this series is ({sx}, {sy}, {sz}) {self.dtype}")
        if ds.producer:
            raise FailedPrecondition(f"dataset {ds.name!r} already has a producer streaming to it")

    def _producing(self, on: bool) -> None:
        if self.ds is not None:
            self.ds.producer = on

    # ------------------------------------------------------------ stages
    def _take_buffer(self) -> tuple[np.ndarray, bool]:
        """A step buffer, and whether it is the device volume's own memory. Once the series
        exists, the step is assembled in memory of the device volume (Volume.take_buffer:
        that of an earlier step no render reads any more), which commit_buffer() then shows
        without a copy; before that (and for volumes without it: MPI) a recycled array when
        there is one: fresh 32-256 MB arrays cost a page fault per 4 KiB on first touch (and
        unmapping at free), more than the copy itself. Page-aligned either way, so the
        recorder can write it with O_DIRECT."""
        vol = self.ds.volume if self.ds is not None else None
        if vol is not None and hasattr(vol, "take_buffer"):
            self._free.clear()  # arrays of the first steps: not needed any more
            return vol.take_buffer(), True
        return (self._free.pop() if self._free else aligned_empty(self.shape, self.dtype)), False

    def _give_buffer(self, buf: np.ndarray) -> None:
        if len(self._free) < 2:
            self._free.append(buf)

    async def _receive(self, it, store_q: asyncio.Queue) -> None:
        nz = self.shape[0]
        step: int | None = None
        buf: np.ndarray | None = None
        device_buffer = False
        covered = np.zeros(nz, bool)  # the cross-sections of `step` received so far
        t_first = 0.0
        try:
            async for msg in it:
                if msg.WhichOneof("msg") != "slab":
                    raise InvalidArgument("Acquire: only the first message may be a start")
                s = msg.slab
                if step is None or s.step != step:
                    expected = self.next_step if step is None else step + 1
                    if s.step != expected:
                        raise InvalidArgument(f"slab.step = {s.step}: the next step of {self.name!r} is {expected} "
                                              "(steps are consecutive from AcquireReady.next_step; recorded "
                                              "steps are final)")
                    if step is not None:
                        self.discarded += 1
                        log.warning("%s: step %d incomplete (%d of %d cross-sections); discarded",
                                    self.name, step, int(covered.sum()), nz)
                    step, covered, t_first = s.step, np.zeros(nz, bool), time.perf_counter()
                    self.next_step = step + 1  # if this step is discarded, its index stays a hole
                if buf is None:  # a new step after a complete one (an incomplete one's buffer is reused)
                    buf, device_buffer = self._take_buffer()
                if not s.z0 < s.z1 <= nz:
                    raise InvalidArgument(f"slab z0 = {s.z0}, z1 = {s.z1} must satisfy 0 <= z0 < z1 <= nz = {nz}")
                if covered[s.z0:s.z1].any():
                    z = s.z0 + int(np.argmax(covered[s.z0:s.z1]))
                    raise InvalidArgument(f"slab of step {s.step}, z {s.z0}..{s.z1} overlaps cross-section {z}, "
                                          "which this step already has (slabs must not overlap)")
                data = s.data  # once: each access of a protobuf bytes field makes a copy
                expect = (s.z1 - s.z0) * self.section_bytes
                if len(data) != expect:
                    raise InvalidArgument(f"slab of step {s.step}, z {s.z0}..{s.z1}: {len(data)} bytes, expected "
                                          f"(z1 - z0) x ny x nx x {self.dtype.itemsize} = {expect}")
                # One pass: the copy into the step buffer computes the checksum (the GIL released);
                # a mismatch fails the stream, so the step it was copied into is never shown.
                crc = copy_crc32c(buf[s.z0:s.z1], data)
                if s.HasField("crc32c") and crc != s.crc32c:
                    raise InvalidArgument(f"slab of step {s.step}, z {s.z0}..{s.z1}: crc32c mismatch")
                covered[s.z0:s.z1] = True
                if covered.all():
                    if self.dtype == np.float32 and not np.isfinite(buf).all():
                        raise InvalidArgument(f"step {step} contains NaN or infinite values")
                    await store_q.put((step, buf, device_buffer, (time.perf_counter() - t_first) * 1e3))
                    step = buf = None
            if step is not None:
                self.discarded += 1
                log.warning("%s: stream ended inside step %d; discarded", self.name, step)
            await store_q.put(_END)
        except asyncio.CancelledError:
            raise
        except BaseException as exc:
            await store_q.put(exc)

    async def _store(self, store_q: asyncio.Queue, out_q: asyncio.Queue) -> None:
        seq = 0
        try:
            while True:
                item = await store_q.get()
                if item is _END or isinstance(item, BaseException):
                    await out_q.put(item)
                    return
                step, buf, device_buffer, receive_ms = item
                del item  # no reference may outlive the step: the device reuses its buffer once unheld
                t0 = time.perf_counter()
                recycle = await self._commit(step, buf, device_buffer)
                if recycle:
                    self._give_buffer(buf)
                del buf
                record_ms = (time.perf_counter() - t0) * 1e3
                waited = 0
                if self.policy == "block":
                    assert self.ds is not None, "_commit created the dataset"
                    waited = await self.ds.wait_rendered(self.ds.version, self.block_timeout)
                seq += 1
                await out_q.put(apb.StepAck(step=step, sequence=seq, record_ms=record_ms, receive_ms=receive_ms,
                                            discarded=self.discarded, viewers_waited=waited))
        except asyncio.CancelledError:
            raise
        except BaseException as exc:
            await out_q.put(exc)

    async def _commit(self, step: int, buf: np.ndarray, device_buffer: bool = False) -> bool:
        """Record durably and make visible; both before the ack. True when buf may be reused
        (never a device buffer: the device shows it)."""
        if self.ds is None:
            # The first step of a new series: it fixes the scalar range and creates the dataset.
            rng = self.scalar_range or (float(buf.min()), float(buf.max()))
            if not rng[1] > rng[0]:
                rng = (rng[0], rng[0] + 1.0)
            self.host.datasets.claim(self.name)
            try:
                path = recording_path(self.host.record_dir, self.name)
                if path.exists():
                    raise FailedPrecondition(f"a recording exists at {path} but could not be reopened; "
                                             "move it away or pick another dataset name")
                self.host.sessions.reserve(self.session, self.nbytes, f"time series {self.name!r}")
                try:
                    compression = await asyncio.to_thread(choose_compression, self.host.record_compression, buf)
                    rec = await asyncio.to_thread(Recorder.create, path, self.shape, self.dtype, self.spacing,
                                                  self.origin, rng, compression, self.direction, self.patient_frame)
                    await asyncio.to_thread(rec.write, step, buf)
                    vol = await asyncio.to_thread(self.host.renderer.loader.load_volume, buf, self.spacing,
                                                  self.origin, rng, direction=self.direction)
                except BaseException:
                    # No dataset came of it (read-only or full disk, a bad volume): give the bytes back,
                    # or the session would stay charged for a series it does not hold.
                    self.host.sessions.release(self.session, self.nbytes)
                    raise
                ds = Dataset(self.name, vol, time_series=True, owner=self.session.id, step=step, recorder=rec,
                             owner_principal=self.session.principal.name, patient_frame=self.patient_frame)
                ds.producer = True
            finally:
                self.host.datasets.unclaim(self.name)
            self.ds = self.host.datasets.add(ds)
            return False
        ds = self.ds
        await asyncio.gather(asyncio.to_thread(ds.recorder.write, step, buf),
                             asyncio.to_thread(ds.commit_step, step, buf, device_buffer))
        ds.notify()
        return not device_buffer  # else both copied the step out of buf: it may be reused
