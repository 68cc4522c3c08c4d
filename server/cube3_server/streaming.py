"""StreamFrames: frames for one viewer while it steers, latest wins.

The loop renders a frame only after the previous one was handed to the transport, and
always from the newest state (camera, parameters, time step), so a slow viewer gets
fresh frames instead of a growing queue and a viewer that stops reading costs nothing
but the one frame in flight: memory stays bounded. While the view keeps changing,
frames are reduced (Interaction.scale, JPEG quality); `still_ms` after the last change a
full-quality frame follows, as ParaView and trame do. A camera or parameter update that
arrives while the still frame renders cancels it (cube3.CancelToken): the device stops
between tiles, the frame is never sent and the worker renders the update.

With a target frame rate (StreamStart.target_fps, 30 unless set; 0: off) the reduction of each
interactive frame is chosen by a frame_rate.FrameRateController from the measured cost of the
frames before. When the view stops, frames are refined stage by stage (full, then supersampled
if asked), each cancelled like the still frame. Updates that arrive while a frame renders are
merged into the next frame, which lists their update_ids.
"""
from __future__ import annotations

import asyncio
import importlib
import math
import time

import grpc

import cube3
from cube3 import vocabulary as voc
from cube3.h264 import H264Encoder
from cube3_wire import decode as P, encode as E
from cube3_wire.types import FrameLevel, View
from cube3_wire.v1 import render_pb2 as pb

from . import frame_rate as F, rendering as R
from .edge import first_message
from .errors import InvalidArgument, NotFound, status_of

# Errors of one update that leave the stream going: the update is refused, the state stays.
RECOVERABLE = (grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.NOT_FOUND, grpc.StatusCode.OUT_OF_RANGE)

# FrameLevel.Stage: a stream's frames of one view come in this order.
INTERACTIVE, FULL, SUPERSAMPLED = 1, 2, 3
DEFAULT_TARGET_FPS = 30.0
MAX_TARGET_FPS = 240.0
MAX_SUPERSAMPLE = 4
# With a target frame rate, interactive frames of these stream encodings are sent as JPEG.
JPEG_WHILE_STEERING = ("png", "jpeg")


class FrameStream:
    def __init__(self, host, request_iterator):
        self.host = host
        self._requests = request_iterator
        self.wake = asyncio.Event()
        self.rendered_version = -1   # the live-volume version of the last frame handed out
        self.writing_since = None    # when the frame in flight was handed to the transport
        self.following_live = True
        self.generation = 0
        self._error: BaseException | None = None
        self._input_done = False     # the client half-closed: no more updates will come
        self.update_id = 0           # the client's id of the newest update applied
        self._refused: list[pb.UpdateRefused] = []  # refusals not sent yet
        self._last_change = -math.inf
        self._updates: list[tuple[int, int]] = []  # (generation, update_id) applied, not yet shown
        self._shown_generation = 0                 # the newest generation a sent frame showed
        self.rate: F.FrameRateController | None = None
        self._rate_key: tuple | None = None        # what the controller's ladder was made for
        # Time control: ("live",) | ("fixed", step) | ("play", first_pos, t0, rate, loop)
        self._time: tuple = ("live",)
        self._h264 = H264Encoder()  # this stream's video encoder (FORMAT_H264; opens on its first frame)

    async def run(self):
        it, start = await first_message(self._requests, "msg", "start", "StreamFrames")
        session = self.host.session(start.session_id)
        self.view = P.view(start.params, self.host.limits.max_image_side, "start.params", stream=True)
        ia = start.interaction
        self.scale = ia.scale or 0.5
        self.inter_quality = ia.quality or 50
        self.still_s = (ia.still_ms or 150.0) / 1e3
        self.sd_scale = ia.sample_distance_scale or (2.0 if self.scale < 1 else 1.0)
        if not (0 < self.scale <= 1 and 1 <= self.inter_quality <= 100 and math.isfinite(self.still_s)
                and self.still_s >= 0 and 1 <= self.sd_scale <= 8):
            raise InvalidArgument(f"start.interaction = (scale {ia.scale}, quality {ia.quality}, still_ms "
                                  f"{ia.still_ms}, sample_distance_scale {ia.sample_distance_scale}) must have "
                                  "scale in (0, 1], quality in 1..100, still_ms >= 0 and sample_distance_scale "
                                  "in [1, 8]")
        self.target_fps = start.target_fps if start.HasField("target_fps") else DEFAULT_TARGET_FPS
        if not (math.isfinite(self.target_fps) and 0 <= self.target_fps <= MAX_TARGET_FPS):
            raise InvalidArgument(f"start.target_fps = {start.target_fps} must be in [0, {MAX_TARGET_FPS:g}] "
                                  "(0: no target)")
        if ia.min_width > self.view.width:
            raise InvalidArgument(f"start.interaction.min_width = {ia.min_width} must be at most the frame's "
                                  f"width, {self.view.width}")
        self.min_width = ia.min_width
        self.supersample = ia.still_supersample or 1
        if self.supersample > MAX_SUPERSAMPLE:
            raise InvalidArgument(f"start.interaction.still_supersample = {ia.still_supersample} must be in "
                                  f"0..{MAX_SUPERSAMPLE}")
        wait = min(max(0.0, start.wait_s if math.isfinite(start.wait_s) else 0.0), 3600.0)
        self.ds = await self.host.datasets.wait_for(start.dataset, wait, session.id) if wait else \
            self.host.datasets.get(start.dataset, session.id)
        if self.view.format == "h264":  # PyAV loads FFmpeg's libraries (~50 ms): not on the loop
            await asyncio.to_thread(importlib.import_module, "av")
        self.host.sessions.stream_started(session)
        self.ds.listen(self)
        reader = asyncio.get_running_loop().create_task(self._read(it))
        try:
            async for frame in self._frames():
                self.writing_since = time.monotonic()
                yield frame
                self.writing_since = None
        finally:
            self.writing_since = None
            reader.cancel()
            self.ds.unlisten(self)
            self.host.sessions.stream_ended(session)

    def stalled(self, after_s: float = 1.0) -> bool:
        """The viewer stopped reading: its last frame has waited for the transport this long."""
        t = self.writing_since
        return t is not None and time.monotonic() - t > after_s

    # ------------------------------------------------------------ input
    async def _read(self, it) -> None:
        try:
            async for msg in it:
                try:
                    self._apply(msg)
                except Exception as exc:
                    st = status_of(exc)
                    if st is None or st[0] not in RECOVERABLE:
                        raise
                    self.generation += 1  # it counts, as the client counts what it sent
                    self._refused.append(pb.UpdateRefused(update_id=msg.update_id, generation=self.generation,
                                                          code=st[0].value[0], message=st[1]))
                self.wake.set()
            self._input_done = True  # half-close: answer what is outstanding, then end with OK
            self.wake.set()
        except asyncio.CancelledError:
            raise
        except BaseException as exc:  # a bad update ends the stream with its status
            self._error = exc
            self.wake.set()

    def _apply(self, msg: pb.StreamRequest) -> None:
        kind = msg.WhichOneof("msg")
        if kind == "camera":
            cam = P.camera(msg.camera, "camera")
            self.view = View(cam, self.view.width, self.view.height, self.view.kwargs, self.view.format,
                               self.view.quality)
        elif kind == "params":
            self.view = P.view(msg.params, self.host.limits.max_image_side, stream=True)
        elif kind == "time":
            self._set_time(msg.time)
        else:
            raise InvalidArgument(f"StreamFrames: unexpected message {kind!r} after the start")
        self.generation += 1
        self.update_id = msg.update_id
        self._updates.append((self.generation, msg.update_id))
        if kind != "time":
            self._last_change = time.monotonic()

    def _set_time(self, t: pb.TimeControl) -> None:
        A = pb.TimeControl
        if t.action == A.FOLLOW_LIVE:
            self._time = ("live",)
        elif t.action == A.SEEK:
            self._recorded(t.step)
            self._time = ("fixed", int(t.step))
        elif t.action == A.PLAY:
            steps = self._recorded(None)
            rate = t.steps_per_second or 10.0
            if not (math.isfinite(rate) and 0 < rate <= 1000):
                raise InvalidArgument(f"time.steps_per_second = {t.steps_per_second} must be in (0, 1000]")
            first = next((i for i, s in enumerate(steps) if s >= t.step), len(steps) - 1)
            self._time = ("play", first, time.monotonic(), rate, bool(t.loop))
        elif t.action == A.PAUSE:
            self._time = ("fixed", self._step_now())
        else:
            raise InvalidArgument(f"time.action = {t.action} is not one of FOLLOW_LIVE, SEEK, PLAY, PAUSE")
        self.following_live = self._time[0] == "live"

    def _recorded(self, step):
        rec = self.ds.recorder
        if rec is None:
            raise InvalidArgument(f"dataset {self.ds.name!r} is not a recorded time series")
        steps = rec.steps()
        if not steps:
            raise NotFound(f"dataset {self.ds.name!r} has no recorded steps yet")
        if step is not None and not rec.has(step):
            raise NotFound(f"time.step = {step} is not recorded for {self.ds.name!r} ({rec.describe_steps()})")
        return steps

    def _step_now(self) -> int | None:
        """The step to show now: None for the live volume."""
        kind = self._time[0]
        if kind == "live":
            return None
        if kind == "fixed":
            return self._time[1]
        _, first, t0, rate, loop = self._time
        steps = self.ds.recorder.steps()
        pos = first + int((time.monotonic() - t0) * rate)
        pos = pos % len(steps) if loop else min(pos, len(steps) - 1)
        return steps[pos]

    def _next_tick(self) -> float | None:
        """Seconds until the played step changes (None when not playing)."""
        if self._time[0] != "play":
            return None
        _, first, t0, rate, loop = self._time
        el = (time.monotonic() - t0) * rate
        if not loop and first + int(el) >= len(self.ds.recorder.steps()) - 1:
            return None
        return (math.floor(el) + 1 - el) / rate + 1e-3

    # ------------------------------------------------------------ output
    def _encode_h264(self, img, view: View, cancel, stage: int) -> bytes:
        """A FORMAT_H264 frame (on a render worker): a key frame for every refinement (still
        frame), P frames while steering; a frame cancelled before its encode is not encoded,
        and one cancelled after it is never sent, so the next frame is a key frame (H264Encoder)."""
        data = self._h264.encode(img, view.quality, key=stage != INTERACTIVE,
                                 skip=None if cancel is None else lambda: cancel.cancelled)
        if data is None:
            raise cube3.RenderCancelled("render cancelled")
        return data

    def _interactive_now(self) -> bool:
        # Reduced frames only when reducing changes something (else the still frame would repeat it).
        reduces = self.target_fps > 0 or self.scale < 1 or self.sd_scale > 1 or (
            self.view.format in voc.QUALITY_ENCODINGS and self.inter_quality < self.view.quality)
        return reduces and time.monotonic() - self._last_change < self.still_s

    def _supersample(self) -> int:
        """The still_supersample that fits the server's largest image (1: no supersampled stage)."""
        side = max(self.view.width, self.view.height)
        return max(1, min(self.supersample, self.host.limits.max_image_side // side))

    def _controller(self) -> F.FrameRateController | None:
        """The level controller for the current view (a new ladder when the width or encoding changed)."""
        if self.target_fps <= 0:
            return None
        v = self.view
        sampled = self._spacing() is not None  # a mesh has no sample distance (its level of detail has)
        key = (v.width, v.format, v.quality, sampled)
        if key != self._rate_key:
            top = min(80, v.quality) if v.format in voc.QUALITY_ENCODINGS else 80
            rungs = F.ladder(v.width, self.min_width or max(1, v.width // 4), top, min(top, self.inter_quality),
                             sampled)
            old = self.rate.level if self.rate is not None else F.Rung(self.scale, self.sd_scale, 0)
            self.rate = F.FrameRateController(self.target_fps, rungs,
                                              F.start_rung(rungs, old.scale, old.sd_scale if sampled else 1.0))
            self._rate_key = key
        return self.rate

    async def _still_or_steer(self, job: asyncio.Future, token, stage: int) -> bool:
        """Wait for a refinement frame's render; False (the render cancelled and the job dropped)
        if an update arrives meanwhile that makes the view interactive (any update, for a
        supersampled frame; a full frame that no reduced frame could replace is finished): the
        device stops between tiles and the worker renders the steering frame at once instead of
        after the refinement nobody wants any more."""
        submitted = self.generation
        while not job.done():
            self.wake.clear()
            waiter = asyncio.ensure_future(self.wake.wait())
            try:
                await asyncio.wait({job, waiter}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                waiter.cancel()
            if not job.done() and (self._error is not None or (self.generation != submitted and (
                    stage == SUPERSAMPLED or self._interactive_now()))):
                token.cancel()  # the device stops between tiles; the frame is never sent
                job.cancel()
                self.wake.set()
                return False
        return True

    def _view_at(self, stage: int, rate: F.FrameRateController | None):
        """(View, FrameLevel, rung) of a frame of `stage` for the current view."""
        view = self.view
        if stage == FULL:
            return view, FrameLevel(FULL, quality=_lossy_quality(view)), None
        if stage == SUPERSAMPLED:
            k = self._supersample()
            level = FrameLevel(SUPERSAMPLED, quality=_lossy_quality(view), supersample=k)
            return view.replace(supersample=k), level, None
        spacing = self._spacing()
        if rate is not None:
            rung = rate.rung
            lv = rate.rungs[rung]
            w, h = max(1, round(view.width * lv.scale)), max(1, round(view.height * lv.scale))
            # Interactive frames of an image stream (PNG or JPEG) move as JPEG; raw RGBA8 and EXR
            # streams keep their format (their clients may have no JPEG decoder, or need floats),
            # and so do H.264 streams (P frames of one size; a new size restarts with a key frame).
            fmt = "jpeg" if view.format in JPEG_WHILE_STEERING else view.format
            q = lv.quality if fmt in voc.QUALITY_ENCODINGS else view.quality
            view = View(view.camera, w, h, view.kwargs, fmt, q)
            sd, rung_of = lv.sd_scale, (rung, len(rate.rungs))
        else:
            view, sd, rung_of = view.scaled(self.scale, self.inter_quality), self.sd_scale, (0, 0)
        if spacing is None:
            sd = 1.0
        elif sd != 1:
            base = view.kwargs.get("sample_distance") or min(spacing)
            view = view.replace(kwargs={**view.kwargs, "sample_distance": base * sd})
        level = FrameLevel(INTERACTIVE, view.width / self.view.width, sd, _lossy_quality(view), 1, *rung_of,
                           mesh_proxy=self._lod() is not None)
        return view, level, rung_of[0] if rate is not None else None

    def _lod(self):
        """The mesh's level of detail (cube3.mesh_proxy.MeshProxy) that its interactive frames
        ray-cast, once built; None for a volume or a mesh without one."""
        return getattr(self.ds, "proxy", None)

    def _spacing(self):
        """The voxel size interactive frames sample at: the volume's, the level of detail's, or None."""
        lod = self._lod()
        return lod.spacing if lod is not None else getattr(self.ds.volume, "spacing", None)

    def _current_view(self, stage: int, rate: F.FrameRateController | None):
        """(View, tag) as of now; called on a render worker thread when it takes the job."""
        generation, update_id = self.generation, self.update_id
        view, level, rung = self._view_at(stage, rate)
        return view, (generation, update_id, level, rung)

    def _next_stage(self, key, last_key, last_stage, interactive: bool) -> int | None:
        """The stage of the next frame for state `key`, or None when nothing is owed."""
        if interactive:
            return INTERACTIVE if key != last_key or last_stage != INTERACTIVE else None
        if key != last_key or last_stage == INTERACTIVE:
            return FULL
        if last_stage == FULL and self._supersample() > 1:
            return SUPERSAMPLED
        return None

    def _answered(self, generation: int) -> list[int]:
        """The update_ids a frame showing `generation` is the first to show."""
        ids = [u for g, u in self._updates if self._shown_generation < g <= generation and u]
        self._updates = [(g, u) for g, u in self._updates if g > generation]
        self._shown_generation = max(self._shown_generation, generation)
        return ids

    async def _frames(self):
        seq = 0
        last_key, last_stage = None, None
        while True:
            if self._error is not None:
                raise self._error
            while self._refused:  # no image: `sequence` counts the frames that have one
                yield pb.Frame(refused=self._refused.pop(0))
            step = self._step_now()
            since = time.monotonic() - self._last_change
            interactive = self._interactive_now()
            version = self.ds.version if step is None else step
            key = (self.generation, step is None, version)
            stage = self._next_stage(key, last_key, last_stage, interactive)
            if stage is None:
                if self._input_done and not interactive:
                    return  # the last update's refinements were sent: the stream ends with OK
                timeouts = [t for t in (self.still_s - since if interactive else None, self._next_tick())
                            if t is not None]
                self.wake.clear()
                try:
                    await asyncio.wait_for(self.wake.wait(), min(timeouts) if timeouts else None)
                except asyncio.TimeoutError:
                    pass
                continue
            vol, holder = await self.host.volume_for(self.ds, step)
            if stage == INTERACTIVE and self._lod() is not None:
                vol = self._lod()  # a large mesh steers on its field resampled on a grid
            # The view is read when a render worker takes the job: an update that arrived while
            # the job waited in the queue is in this frame already (latest wins in the queue too).
            rate = self._controller() if stage == INTERACTIVE else None
            token = None if stage == INTERACTIVE else cube3.CancelToken()
            t_submit = time.perf_counter()
            job = asyncio.ensure_future(self.host.renderer.render(
                vol, lambda st=stage, rt=rate: self._current_view(st, rt),
                R.INTERACTIVE if stage == INTERACTIVE else R.STILL, cancel=token,
                encoder=lambda img, v, cancel, st=stage: self._encode_h264(img, v, cancel, st)))
            if token is not None:
                try:
                    done = await self._still_or_steer(job, token, stage)
                except BaseException:  # the stream ends (the viewer left): stop the render too
                    token.cancel()
                    job.cancel()
                    raise
                if not done:
                    continue  # the view changed during a refinement: cancelled; steer now
            try:
                r, (generation, update_id, level, rung) = await job
            except cube3.RenderCancelled:  # not sent (only a cancelled token raises this)
                continue
            if r.format == "h264":  # the next P frame may refer to this one (dropped ones: a key frame)
                self._h264.sent(r.data)
            if rate is not None and rung is not None:
                rate.observe(rung, time.perf_counter() - t_submit)
            shown = holder.step_of(r.version)
            if step is None:
                first_of_version = r.version != self.rendered_version
                self.rendered_version = r.version
                self.ds.rendered(r.version if first_of_version else None)
                version = r.version
            last_key, last_stage = (generation, step is None, version), stage
            seq += 1
            yield E.frame(r, shown, seq, stage == INTERACTIVE, generation, update_id, level,
                          self._answered(generation))


def _lossy_quality(view: View) -> int:
    return view.quality if view.format in voc.QUALITY_ENCODINGS else 0
