"""aiohttp app: the page, and a WebSocket per page bridged to one StreamFrames call.

The bridge is a client of the service like any other (cube3_client.AsyncClient): the page's
menus (modes, presets) come from the server's Describe, its colour maps from cube3.presets,
its dataset list from ListDatasets. A preset goes to the server by name, which resolves it
against the dataset; a colour map goes as explicit points over the window with the page's
opacity ramp. When the server goes away (restarts), the bridge says "reconnecting" to the page
and starts over with a new channel and the page's view, until the server answers again."""
from __future__ import annotations

import asyncio
import hmac
import itertools
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import grpc
from aiohttp import WSMsgType, web

from cube3 import presets
from cube3.presets import PresetRef
from cube3.vocabulary import DEFAULT_IMAGE_SIZE, DEFAULT_MODE, PROJECTION_MODES
from cube3_client import AsyncClient
from cube3_client.aio import FrameStream
from cube3_wire.decode import dataset_bounds
from cube3_wire.v1 import render_pb2 as pb

log = logging.getLogger("cube3.web")
STATIC = Path(__file__).resolve().parent / "static"
MAX_SIDE = 2048
# Play's rate when neither the page (?fps=) nor the arrivals of the series' steps give one.
DEFAULT_PLAY_FPS = 5.0
# Errors after which the bridge reconnects (the server restarting or going away) rather than
# telling the page and stopping.
TRANSIENT = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED, grpc.StatusCode.ABORTED,
             grpc.StatusCode.DEADLINE_EXCEEDED)


@dataclass(frozen=True)
class PageVocabulary:
    """The modes and presets the server offers (its Describe answer), as the page's menus."""

    modes: dict[str, str]           # mode -> its default preset
    presets: dict[str, pb.PresetInfo]

    @classmethod
    def of(cls, d: pb.DescribeResponse) -> PageVocabulary:
        return cls({m.name: m.default_preset for m in d.modes}, {p.name: p for p in d.presets})

    def message(self) -> dict:
        return {"type": "vocabulary", "modes": list(self.modes), "mode_presets": self.modes,
                "presets": [{"name": p.name, "description": p.description, "mode": p.mode}
                            for p in self.presets.values()],
                "colormaps": list(presets.COLORMAPS),
                "default_opacity": {m: list(default_opacity(m)) for m in self.modes}}


def default_opacity(mode: str) -> tuple[float, float]:
    """A colour map's opacity ramp when the page sets none: up to 1 for the projections (their
    brightness is the opacity over the background, as mip-grey's), else the 'ramp' preset's 0.5."""
    return (0.0, 1.0) if mode in PROJECTION_MODES else (0.0, 0.5)


@dataclass
class View:
    """What a page asks for; the camera is the data's framing orbited by azimuth/elevation."""

    vocabulary: PageVocabulary = field(repr=False)
    azimuth: float = 30.0
    elevation: float = 20.0
    zoom: float = 1.0
    width: int = DEFAULT_IMAGE_SIZE[0]
    height: int = DEFAULT_IMAGE_SIZE[1]
    mode: str = DEFAULT_MODE
    preset: str = ""  # empty: the mode's default preset
    # The window: the scalar range the preset maps (as --range, TransferFunction.range_lo/hi);
    # None: the preset's own, resolved against the data.
    window: tuple[float, float] | None = None
    # A colour map of cube3.presets.COLORMAPS over the window, its opacity a ramp from
    # opacity[0] at the window's low end to opacity[1] at its high end (None: default_opacity).
    # "": the preset's own colours and opacity.
    colormap: str = ""
    opacity: tuple[float, float] | None = None

    def __post_init__(self):
        self.preset = self.preset or self.vocabulary.modes.get(self.mode, "")

    def update(self, msg: dict) -> set[str]:
        """Apply a page message; return which fields changed. Bad values raise ValueError and
        change nothing. A new mode without a preset takes that mode's default preset, as the
        CLI does."""
        trial = replace(self)
        changed = trial._apply(msg)
        self.__dict__.update(vars(trial))
        return changed

    def _apply(self, msg: dict) -> set[str]:
        changed = set()
        kinds: tuple[tuple[str, Callable[[Any], Any]], ...] = (
            ("azimuth", float), ("elevation", float), ("zoom", float), ("width", int), ("height", int),
            ("mode", str), ("preset", str), ("colormap", str))
        for key, kind in kinds:
            if key in msg:
                try:
                    value = kind(msg[key])
                except (TypeError, ValueError):
                    raise ValueError(f"{key} = {msg[key]!r} is not a {getattr(kind, '__name__', kind)}") from None
                if kind is float and not math.isfinite(value):
                    raise ValueError(f"{key} = {value} is not finite")
                if value != getattr(self, key):
                    setattr(self, key, value)
                    changed.add(key)
        for key, check in (("window", _window), ("opacity", _opacity)):
            if key in msg:
                value = check(msg[key])
                if value != getattr(self, key):
                    setattr(self, key, value)
                    changed.add(key)
        self.elevation = max(-89.0, min(89.0, self.elevation))  # view_up never parallel to the view
        self.zoom = max(0.05, min(50.0, self.zoom))
        self.width = max(16, min(MAX_SIDE, self.width))
        self.height = max(16, min(MAX_SIDE, self.height))
        modes, known = self.vocabulary.modes, self.vocabulary.presets
        if self.mode not in modes:
            raise ValueError(f"mode = {self.mode!r} is not one of {', '.join(modes)}")
        if "mode" in changed and "preset" not in msg:
            self.preset = modes[self.mode]
            changed.add("preset")
        if self.preset not in known:
            raise ValueError(f"preset = {self.preset!r} is not one of {', '.join(known)}")
        if self.colormap and self.colormap not in presets.COLORMAPS:
            raise ValueError(f"colormap = {self.colormap!r} is not one of {', '.join(presets.COLORMAPS)} "
                             f"(or empty: the preset's own colours)")
        return changed

    def transfer_function(self):
        """What the server is asked to draw with: the preset by name (with the window as its
        range), or the colour map's points over the window with the opacity ramp."""
        if not self.colormap:
            return PresetRef(self.preset, self.window)
        return presets.colormap(self.colormap, self.window, self.opacity or default_opacity(self.mode))


def _two_numbers(key: str, value, form: str) -> tuple[float, float] | None:
    """A page's pair of numbers (a JSON list of two); None for null."""
    if value is None:
        return None
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{key} = {value!r} must be {form} or null") from None
    return a, b


def _window(value) -> tuple[float, float] | None:
    """A page's window: [lo, hi] with lo < hi, finite; null for the preset's own range."""
    pair = _two_numbers("window", value, "[lo, hi]")
    if pair is not None and not (math.isfinite(pair[0]) and math.isfinite(pair[1]) and pair[1] > pair[0]):
        raise ValueError(f"window = [{pair[0]}, {pair[1]}] must be finite with lo < hi")
    return pair


def _opacity(value) -> tuple[float, float] | None:
    """A page's opacity ramp: [at the window's low end, at its high end], each in [0, 1]; null
    for the colour map's default."""
    pair = _two_numbers("opacity", value, "[low, high]")
    if pair is not None and not all(0.0 <= v <= 1.0 for v in pair):
        raise ValueError(f"opacity = [{pair[0]}, {pair[1]}] must be two numbers in [0, 1]")
    return pair


def screen_axes(camera) -> list[list[float]]:
    """Where the world's x, y and z axes point on the screen (right, up) for this camera: the
    page draws them as the orientation marker, from the camera the server renders with."""
    import numpy as np

    back = -camera.direction
    up = np.asarray(camera.view_up, dtype=np.float64)
    up = up - np.dot(up, back) * back
    up /= np.linalg.norm(up)
    right = np.cross(up, back)
    return [[round(float(right[i]), 4), round(float(up[i]), 4)] for i in range(3)]


def patient_frame(info) -> str:
    """The dataset's patient frame ("RAS": world x, y, z = Right, Anterior, Superior), "" for
    data without one (a DatasetInfo from before the field, too)."""
    return getattr(info, "patient_frame", "") or ""


def camera_for(info, view: View):
    """The data's framing orbited by the page's azimuth (about the view-up axis: a turntable)
    and elevation. Patient data start from the anterior view with superior up (3D Slicer's A
    view, cube3.camera.default_view), so the turntable turns about the patient's head-foot axis;
    other data from the front (looking down -z, y up), turning about y."""
    from cube3.camera import default_view

    from ..options import orbit_camera

    return orbit_camera(dataset_bounds(info), view.azimuth, view.elevation, view.zoom,
                        view=default_view(patient_frame(info)))


def look_for(info, view: View) -> dict:
    """Render keyword arguments of the page's mode and preset: the preset goes by name, and the
    server resolves it against the dataset exactly as `cube3 render` resolves it against a file
    (its range, percentiles, label values; a label volume gets the 2D label table)."""
    return {"mode": view.mode, "transfer_function": view.transfer_function(),
            "shading": view.vocabulary.presets[view.preset].shading}


def info_message(info) -> dict:
    return {"type": "info", "dataset": info.name, "dims": list(info.dims), "time_series": info.time_series,
            "steps": list(info.recorded_steps), "live_step": info.live_step,
            "range": [info.scalar_min, info.scalar_max], "patient_frame": patient_frame(info)}


def datasets_message(infos) -> dict:
    return {"type": "datasets", "datasets": [
        {"name": d.name, "mesh": d.mesh, "time_series": d.time_series,
         "dims": list(d.dims), "steps": len(d.recorded_steps)} for d in sorted(infos, key=lambda d: d.name)]}


@dataclass
class Live:
    """A page's view of one dataset, once the dataset exists and its stream has started."""

    view: View
    info: pb.DatasetInfo
    stream: FrameStream
    steps: set[int]


@dataclass
class TimeState:
    """What the page asked of time, kept across reconnects: follow the live step, stay on a
    recorded step, or play the recorded steps."""

    live: bool = True
    step: int | None = None
    playing: bool = False
    fps: float | None = None  # the page's own rate (?fps=), else the series' (play_rate)


def play_rate(arrivals: list[float], asked: float | None) -> tuple[float, str]:
    """Play's steps per second and where it comes from: the page's (?fps=), else the rate the
    series' steps arrived at while this page watched (the acquisition's own rate; the server
    does not say a series' time step), else DEFAULT_PLAY_FPS."""
    if asked:
        return asked, "the page's fps"
    gaps = sorted(b - a for a, b in itertools.pairwise(arrivals) if b > a)
    if gaps:
        return min(100.0, 1.0 / gaps[len(gaps) // 2]), "the rate the steps arrived at"
    return DEFAULT_PLAY_FPS, "the default"


class Bridge:
    """One page: its session, its StreamFrames call, the pump of frames to the socket. When the
    server goes away it reconnects (a new channel, the page's current view) until it answers."""

    def __init__(self, viewer: WebViewer, ws: web.WebSocketResponse, dataset: str):
        self.ws = ws
        self.dataset = dataset
        self.viewer = viewer
        self.client = self._new_client()
        self.encoding = "jpeg"  # the page's frames; ?encoding=png asks for lossless ones
        self.target_fps = viewer.target_fps  # ?target_fps= overrides
        self.view: View | None = None
        self.time = TimeState()
        self.arrivals: list[float] = []  # when new steps of the series first showed (monotonic s)
        self.inbox: asyncio.Queue[dict | None] = asyncio.Queue()  # the page's messages; None: it left
        self.retry_s = 0.5

    def _new_client(self) -> AsyncClient:
        v = self.viewer
        return AsyncClient(v.grpc_address, token=v.token, client_name="web viewer",
                           root_certificates=v.root_certificates)

    async def run(self, query) -> None:
        reader = asyncio.get_running_loop().create_task(self._read_socket())
        try:
            while not self.ws.closed:
                try:
                    if await self._session(query):
                        return
                    why = "the server ended the stream"
                except grpc.RpcError as exc:
                    if exc.code() not in TRANSIENT:
                        await self._error(f"server: {exc.code().name}: {exc.details()}")
                        return
                    why = f"{exc.code().name}: {exc.details()}"
                await self._send({"type": "status", "reconnecting": True,
                                  "text": f"reconnecting to the server {self.viewer.grpc_address}… ({why})"})
                await self.client.close()
                self.client = self._new_client()
                await asyncio.sleep(self.retry_s)
                self.retry_s = min(5.0, self.retry_s * 2)
        finally:
            reader.cancel()
            await asyncio.gather(reader, return_exceptions=True)
            await self.client.close()

    async def _read_socket(self) -> None:
        """The page's messages into the inbox, for whichever session is running (none while
        reconnecting: they wait there); None when the page goes away."""
        try:
            async for msg in self.ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                try:
                    data = json.loads(msg.data)
                except ValueError:
                    data = None
                await self.inbox.put(data if isinstance(data, dict) else {"type": "not a JSON object"})
        finally:
            await self.inbox.put(None)

    async def _session(self, query) -> bool:
        """One connection to the server: the menus, the dataset, its stream until the page goes
        away (True) or the stream ends (False; its errors are raised)."""
        vocabulary = PageVocabulary.of(await self.client.describe())
        self.retry_s = 0.5  # the server answers
        await self._send(vocabulary.message())
        if self.view is None:
            self.view = View(vocabulary)
            try:
                self.encoding = page_view(self.view, query, self.encoding)
            except ValueError as exc:  # a bad value in the page's URL: said on the page, defaults kept
                await self._error(f"URL: {exc}")
            if query.get("fps"):
                self.time.fps = _fps(query["fps"])
            if query.get("target_fps"):
                try:
                    self.target_fps = check_target_fps(float(query["target_fps"]))
                except ValueError as exc:
                    await self._error(f"URL: {exc}")
        else:
            self.view.vocabulary = vocabulary
        view = self.view
        await self._send({"type": "status", "text": f"waiting for dataset {self.dataset!r}"})
        info = await self._wait_for_dataset()
        if info is None:
            return True
        await self._send({**info_message(info), "axes": screen_axes(camera_for(info, view))})
        stream = self.client.stream(self.dataset, camera_for(info, view), view.width, view.height,
                                    encoding=self.encoding, quality=90,
                                    interaction={"scale": 0.5, "quality": 60, "still_ms": 150},
                                    target_fps=self.target_fps, wait=5.0, **look_for(info, view))
        tasks: list[asyncio.Task] = []
        try:
            await stream.start()
            live = Live(view, info, stream, set(info.recorded_steps))
            await self._restore_time(live)
            loop = asyncio.get_running_loop()
            pump, handler = loop.create_task(self._pump(live)), loop.create_task(self._receive(live))
            tasks = [pump, handler]
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await stream.close()
        if handler in done:
            handler.result()
            return True
        pump.result()  # the stream's error, if it failed
        return self.ws.closed

    async def _wait_for_dataset(self) -> pb.DatasetInfo | None:
        """The page's dataset once it exists; meanwhile the page gets the server's dataset list
        (again whenever it changes) and a message that the name is not there, so a wrong name
        or a bare URL can pick another."""
        listed = None
        while not self.ws.closed:
            infos = await self.client.list_datasets()
            names = sorted(d.name for d in infos)
            if names != listed:
                listed = names
                await self._send(datasets_message(infos))
                if self.dataset in names:
                    return await self.client.get_dataset(self.dataset)
                await self._send({"type": "status", "missing": True, "text":
                                  f"no dataset {self.dataset!r} on this server (it has: {', '.join(names) or 'none'}): "
                                  f"pick one from the menu, or wait here for it to appear"})
            try:
                return await self.client.get_dataset(self.dataset, wait=2.0)
            except grpc.RpcError as exc:
                if exc.code() not in (grpc.StatusCode.NOT_FOUND, grpc.StatusCode.DEADLINE_EXCEEDED):
                    raise
                await asyncio.sleep(0.5)
        return None

    async def _restore_time(self, live: Live) -> None:
        """After a reconnect, the step or the play the page had asked for."""
        if self.time.playing:
            await self._play(live, self.time.step)
        elif not self.time.live and self.time.step is not None and self.time.step in live.steps:
            await live.stream.seek(self.time.step)

    async def _pump(self, live: Live) -> None:
        try:
            async for frame in live.stream:
                if frame.time_step >= 0 and frame.time_step not in live.steps:
                    self.arrivals = [*self.arrivals[-20:], time.monotonic()]
                    live.info = await self.client.get_dataset(self.dataset)
                    live.steps = set(live.info.recorded_steps) | {frame.time_step}
                    await self._send(info_message(live.info))
                await self._send({
                    "type": "frame", "sequence": frame.sequence, "time_step": frame.time_step,
                    "width": frame.width, "height": frame.height, "format": frame.format,
                    "render_ms": frame.render_ms, "encode_ms": frame.encode_ms, "interactive": frame.interactive,
                    "generation": frame.params_generation, "sent": time.time() * 1000.0,
                    "level": level_message(frame.level)})
                await self.ws.send_bytes(frame.data)
        except (ConnectionResetError, RuntimeError):  # the page went away mid-send
            pass

    async def _receive(self, live: Live) -> None:
        while (data := await self.inbox.get()) is not None:
            try:
                await self._handle(live, data)
            except ValueError as exc:
                await self._error(str(exc))

    async def _handle(self, live: Live, data: dict) -> None:
        kind = data.get("type")
        if kind == "view":
            view = live.view
            changed = view.update(data)
            if changed & {"mode", "preset", "width", "height", "window", "colormap", "opacity"}:
                gen = await live.stream.set_params(camera_for(live.info, view), view.width, view.height,
                                                   encoding=self.encoding, quality=90, **look_for(live.info, view))
            elif changed:
                gen = await live.stream.set_camera(camera_for(live.info, view))
            else:
                return
            await self._send({"type": "ack", "id": data.get("id"), "generation": gen,
                              "axes": screen_axes(camera_for(live.info, view))})
        elif kind == "time":
            await self._send({"type": "ack", "id": data.get("id"), **await self._time(live, data)})
        else:
            raise ValueError(f"unknown message type {kind!r} (expected 'view' or 'time')")

    async def _time(self, live: Live, data: dict) -> dict:
        """A page's time message: {live: true}, {step: N}, {play: true, step: N}, {pause: true}."""
        step = data.get("step")
        if step is not None:
            try:
                step = int(step)
            except (TypeError, ValueError):
                raise ValueError(f"step = {step!r} is not an integer") from None
        if data.get("live"):
            self.time = replace(self.time, live=True, playing=False)
            return {"generation": await live.stream.follow_live()}
        if data.get("play"):
            if not live.info.time_series or len(live.steps) < 2:
                raise ValueError(f"dataset {self.dataset!r} has no recorded steps to play")
            return await self._play(live, step)
        if data.get("pause"):
            self.time = replace(self.time, live=False, playing=False)
            return {"generation": await live.stream.pause()}
        if step is None:
            raise ValueError("a time message needs live, play, pause or step")
        self.time = replace(self.time, live=False, playing=False, step=step)
        return {"generation": await live.stream.seek(step)}

    async def _play(self, live: Live, step: int | None) -> dict:
        """Play the recorded steps from `step` (the first if none) in a loop, at play_rate."""
        fps, source = play_rate(self.arrivals, self.time.fps)
        self.time = replace(self.time, live=False, playing=True, step=step)
        gen = await live.stream.play(start=step or 0, steps_per_second=fps, loop=True)
        return {"generation": gen, "fps": fps, "fps_source": source}

    async def _send(self, msg: dict) -> None:
        if not self.ws.closed:
            try:
                await self.ws.send_json(msg)
            except (ConnectionResetError, RuntimeError):  # the page went away
                pass

    async def _error(self, text: str) -> None:
        log.info("web viewer: %s", text)
        await self._send({"type": "error", "text": text})


def _fps(value) -> float:
    try:
        fps = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"fps = {value!r} is not a number") from None
    if not (math.isfinite(fps) and 0 < fps <= 100):
        raise ValueError(f"fps = {fps} must be in (0, 100]")
    return fps


PAGE_ENCODINGS = ("jpeg", "png")


def _pair(text: str) -> list[str]:
    return [t for t in text.replace(" ", "").split(",") if t] if text else []


DEFAULT_TARGET_FPS = 30.0  # the service's own default (StreamStart.target_fps)


def check_target_fps(fps: float) -> float:
    if not 0 <= fps <= 240:
        raise ValueError(f"target_fps = {fps:g} must be in 0..240 (0: no target, fixed reduced frames)")
    return float(fps)


def level_message(level) -> dict | None:
    """A frame's level (cube3_client.FrameLevel) for the page: its stage and reduction."""
    if level is None:
        return None
    stage = {1: "interactive", 2: "full", 3: "supersampled"}.get(int(level.stage), "")
    return {"stage": stage, "image_scale": level.image_scale, "sample_distance_scale": level.sample_distance_scale,
            "quality": level.quality, "rung": level.rung, "rungs": level.rungs, "mesh_proxy": level.mesh_proxy}


def page_view(view: View, query, encoding: str) -> str:
    """The first view of a page from its URL (also the query of /frame): ?size=PX (or
    width/height), azimuth, elevation, zoom, mode, preset, window=LO,HI, colormap=NAME,
    opacity=LOW,HIGH, encoding=jpeg|png (png: lossless frames, e.g. for a screenshot); returns
    the encoding."""
    update: dict = {}
    if "size" in query:
        update["width"] = update["height"] = query["size"]
    for key in ("width", "height", "azimuth", "elevation", "zoom", "mode", "preset", "colormap"):
        if key in query:
            update[key] = query[key]
    for key in ("window", "opacity"):
        if query.get(key):
            update[key] = _pair(query[key])
    encoding = query.get("encoding", encoding)
    if encoding not in PAGE_ENCODINGS:
        raise ValueError(f"encoding = {encoding!r} is not one of {', '.join(PAGE_ENCODINGS)}")
    view.update(update)
    return encoding


PROTOCOL = "cube3"


def page_token(request: web.Request) -> str:
    auth = request.headers.get("Authorization", "")
    if auth.startswith("Bearer "):
        return auth[len("Bearer "):]
    for p in request.headers.get("Sec-WebSocket-Protocol", "").split(","):
        if p.strip().startswith("bearer."):
            return p.strip()[len("bearer."):]
    return request.query.get("token", "")


class WebViewer:
    """The aiohttp application of the viewer, bridged to the gRPC server at grpc_address."""

    def __init__(self, grpc_address: str, token: str | None = None, default_dataset: str = "live",
                 target_fps: float = DEFAULT_TARGET_FPS):
        self.grpc_address = grpc_address
        self.target_fps = target_fps  # what a page's stream holds while it is dragged (?target_fps= overrides)
        self.token = token
        self.default_dataset = default_dataset
        self.app = web.Application()
        self.app.router.add_get("/", self.index)
        self.app.router.add_get("/healthz", self.health)
        self.app.router.add_get("/ws", self.websocket)
        self.app.router.add_get("/frame", self.first_frame)
        self.app.router.add_static("/static/", STATIC)
        self.sockets: set[web.WebSocketResponse] = set()
        self.root_certificates: bytes | None = None  # a TLS server's certificate, for the bridge's channel
        self.app.on_shutdown.append(self._close_sockets)

    async def index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html")

    async def health(self, request: web.Request) -> web.Response:
        return web.Response(text="ok")

    def _check_token(self, request: web.Request) -> None:
        if self.token and not hmac.compare_digest(page_token(request).encode(), self.token.encode()):
            raise web.HTTPUnauthorized(text="this viewer needs the server's bearer token (Authorization: Bearer "
                                            "TOKEN, the subprotocol bearer.TOKEN, or ?token=TOKEN)")

    async def first_frame(self, request: web.Request) -> web.Response:
        """One still frame of a view, over plain HTTP (the query of /ws, and step=N for a
        recorded step). The page shows its first view this way while its stream starts (a
        headless browser taking a screenshot with a virtual clock, --virtual-time-budget, waits
        for a fetch, which it does not for a WebSocket), and its screenshot button fetches the
        full-size PNG still of the current view (encoding=png)."""
        self._check_token(request)
        client = AsyncClient(self.grpc_address, token=self.token, client_name="web viewer frame",
                             root_certificates=self.root_certificates)
        try:
            view = View(PageVocabulary.of(await client.describe()))
            try:
                encoding = page_view(view, request.query, "jpeg")
            except ValueError as exc:
                raise web.HTTPBadRequest(text=f"URL: {exc}") from None
            name = request.query.get("dataset", self.default_dataset)
            try:
                step = int(request.query["step"]) if request.query.get("step") else None
            except ValueError:
                raise web.HTTPBadRequest(text=f"URL: step = {request.query['step']!r} is not an integer") from None
            try:
                info = await client.get_dataset(name, wait=10.0)
                frame = await client.render(name, camera_for(info, view), view.width, view.height, encoding=encoding,
                                            quality=90, time_step=step, **look_for(info, view))
            except grpc.RpcError as exc:
                status = 404 if exc.code() == grpc.StatusCode.NOT_FOUND else 502
                return web.Response(status=status, text=f"server: {exc.code().name}: {exc.details()}")
            return web.Response(body=frame.data, content_type="image/png" if encoding == "png" else "image/jpeg",
                                headers={"Cache-Control": "no-store", "X-Time-Step": str(frame.time_step)})
        finally:
            await client.close()

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        # Only this viewer's own pages: a page on any other site could otherwise open
        # ws://127.0.0.1:8080/ws in the user's browser and read the frames.
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:
            raise web.HTTPForbidden(text=f"WebSocket from another origin ({origin[:100]}) refused")
        # A server that wants a bearer token gets the same from each page: the bridge holds the
        # token, so it must not hand the server to pages without it. The token comes in the
        # Authorization header (programs), the WebSocket subprotocol "bearer.TOKEN" (the page:
        # browsers cannot set headers; URLs land in logs and history), or ?token= (older pages).
        self._check_token(request)
        offered = [p.strip() for p in request.headers.get("Sec-WebSocket-Protocol", "").split(",") if p.strip()]
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=1 << 16,
                                   protocols=[PROTOCOL] if PROTOCOL in offered else ())
        await ws.prepare(request)
        dataset = request.query.get("dataset", self.default_dataset)
        self.sockets.add(ws)
        try:
            await Bridge(self, ws, dataset).run(request.query)
        finally:
            self.sockets.discard(ws)
            await ws.close()
        return ws

    async def _close_sockets(self, app) -> None:
        for ws in list(self.sockets):
            await ws.close(code=1001, message=b"server shutting down")


def create_app(grpc_address: str, token: str | None = None, default_dataset: str = "live",
               root_certificates: bytes | None = None, target_fps: float = DEFAULT_TARGET_FPS) -> web.Application:
    viewer = WebViewer(grpc_address, token, default_dataset, target_fps)
    viewer.root_certificates = root_certificates
    return viewer.app


async def start_web_viewer(grpc_address: str, host: str = "127.0.0.1", port: int = 8080,
                           token: str | None = None, default_dataset: str = "live",
                           tls_cert: str | Path | None = None, tls_key: str | Path | None = None,
                           target_fps: float = DEFAULT_TARGET_FPS):
    """Start the viewer on host:port (0 picks a free port); returns (runner, bound port). With
    tls_cert/tls_key the page is served over HTTPS and the bridge reaches a TLS server trusting
    that certificate (the server's own)."""
    import ssl

    context = None
    root = None
    if tls_cert or tls_key:
        if not (tls_cert and tls_key):
            raise ValueError("TLS needs both a certificate and a key")
        context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        context.load_cert_chain(str(tls_cert), str(tls_key))
        root = Path(tls_cert).read_bytes()
    runner = web.AppRunner(create_app(grpc_address, token, default_dataset, root, check_target_fps(target_fps)),
                           access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port, ssl_context=context)
    await site.start()
    server = site._server
    sockets = getattr(server, "sockets", None)
    bound = sockets[0].getsockname()[1] if sockets else port
    return runner, bound
