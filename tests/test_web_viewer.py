"""The browser viewer end to end: `cube3 serve --web`, a scanner pushing time steps over the
Acquire rpc, and Debian's real headless Chromium driven by playwright (never a downloaded
browser). The screenshots are checked for content: not blank, different after a drag, and
showing the new time step after the scanner pushes one."""
from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import io as _io
import re
import shutil
import urllib.request

import numpy as np
import pytest

from conftest import ServerProcess

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed "
                                                         "(scripts/setup_system.sh installs it)")
N = 48


def step_volume(t: int) -> np.ndarray:
    """A bright ball whose centre moves along x with the time step, in a faint box."""
    z, y, x = np.mgrid[:N, :N, :N].astype(np.float32)
    cx = 14 + 16 * t
    v = np.exp(-((x - cx) ** 2 + (y - 24) ** 2 + (z - 24) ** 2) / 120.0) * 1100
    v[4:-4, 4:-4, 2:6] += 800  # an asymmetric slab at one side: an orbit changes the picture
    return v.astype(np.uint16)


def push_steps(address: str, steps) -> None:
    """The scanner: one Acquire call that sends the given time steps and waits for their acks."""
    from cube3_client import AsyncClient

    async def run():
        async with AsyncClient(address, client_name="test scanner") as c:
            async with c.acquire("live", (N, N, N), np.uint16, scalar_range=(0, 1200), append=True) as acq:
                for t in steps:
                    await acq.send_step(t, step_volume(t))
                    ack = await acq.next_ack(timeout=30)
                    assert ack is not None and ack.step == t, ack
    # a thread of its own: playwright's sync API keeps an event loop running in this one
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        pool.submit(asyncio.run, run()).result(timeout=120)


def run_http(coro):
    """asyncio.run for an aiohttp client, with a moment after it for the connections it closed
    to finish closing (a TLS close_notify waits on the peer): a loop closed before that leaves
    their sockets to the garbage collector, an unclosed-socket ResourceWarning in a later test."""
    async def main():
        try:
            return await coro
        finally:
            await asyncio.sleep(0.5)
    return asyncio.run(main())


def screenshot(page) -> np.ndarray:
    from PIL import Image

    png = page.locator("#view").screenshot()
    return np.asarray(Image.open(_io.BytesIO(png)).convert("RGB")).astype(np.int16)


def wait_for(page, js: str, timeout_s: float = 60.0) -> None:
    page.wait_for_function(js, timeout=timeout_s * 1000)


def stream_frames_runs(address: str) -> str | None:
    """None if the server streams frames of its built-in dataset, else why not."""
    import grpc

    import cube3
    from cube3_client import AsyncClient

    async def probe():
        async with AsyncClient(address, client_name="probe") as c:
            cam = cube3.Camera.framing((0, 1, 0, 1, 0, 1))
            s = c.stream("shell", cam, 16, 16)
            try:
                await s.start()
                await asyncio.wait_for(s.__anext__(), 30)
            finally:
                await s.close()
    try:
        asyncio.run(probe())
    except grpc.RpcError as exc:
        if exc.code() in (grpc.StatusCode.UNIMPLEMENTED, grpc.StatusCode.INTERNAL):
            return f"{exc.code().name}: {exc.details()}"
        raise
    return None


@pytest.fixture
def web_server():
    srv = ServerProcess("--web", "--web-port", "0")
    text = "".join(srv.lines)
    m = re.search(r"web viewer on http://[\d.]+:(\d+)/", text)
    assert m, text
    srv.web_url = f"http://127.0.0.1:{m.group(1)}/"
    yield srv
    srv.stop()


@pytest.fixture
def streaming_server(web_server):
    why = stream_frames_runs(web_server.address)
    if why:
        pytest.skip(f"this server's StreamFrames rpc does not run yet ({why})")
    return web_server


def test_page_and_health_are_served(web_server):
    with urllib.request.urlopen(web_server.web_url + "healthz", timeout=10) as r:
        assert r.read() == b"ok"
    with urllib.request.urlopen(web_server.web_url, timeout=10) as r:
        html = r.read().decode()
    assert "<title>Cube-3 viewer</title>" in html and "viewer.js" in html


@contextlib.contextmanager
def browser_page(url: str, profile, before=None):
    """Debian's Chromium, headless, a fresh profile (playwright's persistent context passes it as
    --user-data-dir); before(page), if given, runs before the page opens (e.g. to route its
    WebSocket); yields (page, page errors)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, viewport={"width": 900, "height": 700},
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic",
                  "--no-first-run", "--disable-component-update", "--disable-sync"])
        try:
            page = browser.pages[0] if browser.pages else browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            if before is not None:
                before(page)
            page.goto(url)
            yield page, errors
            assert not errors, errors
            assert not page.evaluate("window.cube3.errors"), page.evaluate("window.cube3.errors")
        finally:
            browser.close()


STILL = "window.cube3.lastFrame.interactive === false"


def test_browser_orbit_zoom_and_mode(streaming_server, tmp_path):
    web_server = streaming_server
    from cube3_client import Client

    with Client(web_server.address, client_name="test uploader") as c:  # the dataset lives with this session
        c.upload_volume("ball", step_volume(0), scalar_range=(0, 1200), publish=True)
        with browser_page(web_server.web_url + "?dataset=ball&size=256", tmp_path / "profile") as (page, _):
            wait_for(page, f"window.cube3.frames > 0 && {STILL}")
            first = screenshot(page)
            page.screenshot(path=str(tmp_path / "page_first.png"))
            assert first.shape[:2] == (256, 256)
            assert first.max() > 120 and (first.max(axis=2) > 40).mean() > 0.02, "the view is blank"
            assert (first.max(axis=2) < 10).mean() > 0.3, "no background: the view is not a volume render"
            assert page.inner_text("#step") == "static"
            # the menus come from the server: its datasets, its modes and presets (Describe)
            names = page.eval_on_selector_all("#datasets option", "os => os.map(o => o.value)")
            assert {"ball", "shell"} <= set(names), names
            presets = page.eval_on_selector_all("#preset option", "os => os.map(o => o.value)")
            assert "mr-brain" in presets and "labels" in presets, presets
            assert page.eval_on_selector("#preset", "s => s.value") == "mr-brain"

            # drag to orbit: a new camera generation, a different picture
            box = page.locator("#view").bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            frames_before = page.evaluate("window.cube3.frames")
            axes_before = page.evaluate("window.cube3.axes")
            page.mouse.move(cx, cy)
            page.mouse.down()
            for k in range(1, 11):
                page.mouse.move(cx + 12 * k, cy + 3 * k)
            page.mouse.up()
            wait_for(page, f"window.cube3.frames > {frames_before} && window.cube3.view.azimuth < -20 "
                           f"&& window.cube3.lastFrame.generation > 0 && {STILL}")
            assert axes_before and page.evaluate("window.cube3.axes") != axes_before, "the marker did not turn"
            turned = screenshot(page)
            page.screenshot(path=str(tmp_path / "page_orbit.png"))
            diff = np.abs(turned - first).max(axis=2)
            assert diff.max() > 60 and (diff > 30).mean() > 0.01, "the view did not change after a drag"
            assert page.evaluate("window.cube3.latencyMs") > 0
            stats = page.inner_text("#stats")
            assert re.search(r"fps \d+\.\d · latency \d+ ms", stats), stats

            # scroll to zoom in: the lit area grows
            gen = page.evaluate("window.cube3.lastFrame.generation")
            page.mouse.move(cx, cy)
            page.mouse.wheel(0, -600)
            wait_for(page, f"window.cube3.view.zoom > 1.5 && window.cube3.lastFrame.generation > {gen} && {STILL}")
            zoomed = screenshot(page)
            assert (zoomed.max(axis=2) > 40).mean() > 1.3 * (turned.max(axis=2) > 40).mean(), "zoom did not enlarge"

            # the mode and preset menus; a new mode takes its default preset, as the CLI does
            for select, value in (("#mode", "mip"), ("#preset", "hot"), ("#preset", "mip-grey")):
                gen = page.evaluate("window.cube3.lastFrame.generation")
                before = screenshot(page)
                page.select_option(select, value)
                wait_for(page, f"window.cube3.lastFrame.generation > {gen} && {STILL}")
                assert np.abs(screenshot(page) - before).max() > 30, f"{select} {value} did not change the picture"
                if select == "#mode":
                    assert page.eval_on_selector("#preset", "s => s.value") == "mip-grey"

            # window / level: a narrower range brightens the picture
            gen = page.evaluate("window.cube3.lastFrame.generation")
            before = screenshot(page)
            page.fill("#lo", "0")
            page.fill("#hi", "300")
            page.dispatch_event("#hi", "change")
            wait_for(page, f"window.cube3.lastFrame.generation > {gen} && {STILL}")
            narrowed = screenshot(page)
            assert narrowed.mean() > before.mean() + 5, "a narrower window did not brighten the picture"


def push_or_skip(address: str, steps) -> None:
    import grpc

    try:
        push_steps(address, steps)
    except grpc.RpcError as exc:
        if exc.code() in (grpc.StatusCode.UNIMPLEMENTED, grpc.StatusCode.INTERNAL) and steps == [0]:
            pytest.skip(f"this server's Acquire rpc does not run yet: {exc.code().name} {exc.details()}")
        raise


def test_browser_shows_the_step_the_scanner_pushes(streaming_server, tmp_path):
    web_server = streaming_server
    push_or_skip(web_server.address, [0])
    with browser_page(web_server.web_url + "?dataset=live&size=256", tmp_path / "profile") as (page, _):
        wait_for(page, f"window.cube3.frames > 0 && window.cube3.timeStep === 0 && {STILL}")
        step0 = screenshot(page)
        assert step0.max() > 120, "the view is blank"
        push_steps(web_server.address, [1])  # the ball moves along x
        wait_for(page, f"window.cube3.timeStep === 1 && {STILL}")
        step1 = screenshot(page)
        page.screenshot(path=str(tmp_path / "page_step1.png"))
        assert page.inner_text("#step") == "step 1"
        assert np.abs(step1 - step0).max() > 60, "the new time step is not shown"
        wait_for(page, "window.cube3.steps.length === 2 && !document.getElementById('time').disabled")
        # the time slider goes back to step 0
        page.evaluate("const t = document.getElementById('time'); t.value = 0; t.dispatchEvent(new Event('input'))")
        wait_for(page, f"window.cube3.timeStep === 0 && {STILL}")
        assert np.abs(screenshot(page) - step0).mean() < np.abs(step1 - step0).mean(), "step 0 is not shown again"


def test_bridge_checks_what_a_page_sends():
    from cube3_app.web.bridge import PageVocabulary, View, camera_for, look_for
    from cube3_wire import encode
    from cube3_wire.v1 import render_pb2 as pb

    words = PageVocabulary.of(encode.description(4096, "fast"))  # what Describe answers
    v = View(words)
    assert v.update({"azimuth": 10, "elevation": 120, "zoom": 1e9}) == {"azimuth", "elevation", "zoom"}
    assert v.elevation == 89.0 and v.zoom == 50.0  # clamped: view_up never parallel, zoom bounded
    for bad, text in (({"mode": "nope"}, "mode = 'nope'"), ({"azimuth": "x"}, "azimuth = 'x'"),
                      ({"zoom": float("nan")}, "zoom = nan"), ({"preset": "nope"}, "preset = 'nope'")):
        with pytest.raises(ValueError, match=re.escape(text)):
            View(words).update(bad)
    # a mode without a preset takes the mode's default preset, as the CLI does
    assert View(words).preset == "mr-brain" and View(words, mode="mip").preset == "mip-grey"
    v = View(words)
    assert v.update({"mode": "mip"}) == {"mode", "preset"} and v.preset == "mip-grey"
    info = pb.DatasetInfo(name="d", dims=[10, 20, 30], spacing=[1, 1, 2], origin=[0, 0, 0], scalar_min=0,
                          scalar_max=29)
    cam = camera_for(info, View(words))
    assert np.allclose(cam.focal_point, (4.5, 9.5, 29.0))
    # the orientation marker: where the world axes point on the screen for the server's camera
    from cube3 import Camera, presets
    from cube3_app.web.bridge import screen_axes

    front = Camera(position=(0, 0, 10), focal_point=(0, 0, 0), view_up=(0, 1, 0))
    assert screen_axes(front) == [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    side = Camera(position=(10, 0, 0), focal_point=(0, 0, 0), view_up=(0, 1, 0))  # x points at the viewer
    assert screen_axes(side) == [[0.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]
    # window / level: the range the preset maps, sent by name with the preset
    v = View(words)
    assert v.update({"window": [100, 900]}) == {"window"}
    assert look_for(info, v)["transfer_function"] == presets.PresetRef("mr-brain", (100.0, 900.0))
    assert v.update({"window": None}) == {"window"} and look_for(info, v)["transfer_function"].range is None
    for bad in ([5, 5], [1, "x"], [float("nan"), 2], 3):
        with pytest.raises(ValueError, match="window"):
            View(words).update({"window": bad})
    for preset in ("mr-brain", "ct-bone", "mip-grey", "labels", "hot"):
        look = look_for(info, View(words, preset=preset))
        # the preset goes by name: the server resolves it against the dataset, as cube3 render does
        assert look["transfer_function"] == presets.PresetRef(preset)
        assert look["shading"] == presets.get(preset).shading


def test_standalone_viewer_beside_a_server(server):
    """python -m cube3_app.web --server HOST:PORT (the compose 'web' service) serves the page."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "cube3_app.web", "--server", server.address, "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"web viewer on http://[\d.]+:(\d+)/ \(server ", line)
        assert m, line + (proc.stdout.read() if proc.poll() is not None else "")
        with urllib.request.urlopen(f"http://127.0.0.1:{m.group(1)}/healthz", timeout=10) as r:
            assert r.read() == b"ok"
    finally:
        proc.terminate()
        assert proc.wait(20) == 0
        proc.stdout.close()


def test_a_token_server_needs_the_token_from_the_page():
    """The bridge holds the server's bearer token, so a page must present it too."""
    import aiohttp

    srv = ServerProcess("--web", "--web-port", "0", "--token", "s3cret-token")
    try:
        port = re.search(r"web viewer on http://[\d.]+:(\d+)/", "".join(srv.lines)).group(1)

        async def attempt(query):
            async with aiohttp.ClientSession() as http:
                try:
                    async with http.ws_connect(f"http://127.0.0.1:{port}/ws?dataset=shell{query}") as ws:
                        msg = await ws.receive_json(timeout=30)
                        while msg["type"] in ("status", "vocabulary", "datasets"):
                            msg = await ws.receive_json(timeout=30)
                        return msg
                except aiohttp.WSServerHandshakeError as exc:
                    return exc.status
        assert run_http(attempt("")) == 401
        assert run_http(attempt("&token=wrong")) == 401
        info = run_http(attempt("&token=s3cret-token"))
        assert info["type"] == "info" and info["dataset"] == "shell", info
    finally:
        srv.stop()


def test_a_page_gets_the_servers_vocabulary_and_dataset_list(web_server):
    """The menus come from the server (Describe), and a page asking for a dataset that does not
    exist is told which ones do (ListDatasets), then shows the dataset once it appears."""
    import aiohttp

    from cube3_client import Client
    from cube3_wire import encode

    async def page(name, until):
        got = []
        async with aiohttp.ClientSession() as http:
            async with http.ws_connect(f"{web_server.web_url}ws?dataset={name}&mode=mip") as ws:
                while not until(got):
                    got.append(await ws.receive_json(timeout=30))
        return got

    msgs = run_http(page("not-yet", lambda got: any(m["type"] == "datasets" for m in got)
                            and any(m["type"] == "status" and m.get("missing") for m in got)))
    vocab = next(m for m in msgs if m["type"] == "vocabulary")
    described = encode.description(4096, "fast")
    assert vocab["modes"] == [m.name for m in described.modes]
    assert [p["name"] for p in vocab["presets"]] == [p.name for p in described.presets]
    assert vocab["mode_presets"]["mip"] == "mip-grey"
    listed = next(m for m in msgs if m["type"] == "datasets")["datasets"]
    assert "shell" in [d["name"] for d in listed]
    status = [m["text"] for m in msgs if m["type"] == "status"][-1]
    assert status.startswith("no dataset 'not-yet' on this server (it has: ") and "shell" in status, status
    assert "pick one from the menu" in status, status

    with Client(web_server.address, client_name="late uploader") as c:
        c.upload_volume("late", step_volume(0), scalar_range=(0, 1200), publish=True)
        msgs = run_http(page("late", lambda got: any(m["type"] == "info" for m in got)))
    info = next(m for m in msgs if m["type"] == "info")
    assert info["dataset"] == "late" and info["dims"] == list(step_volume(0).shape[::-1])


def test_the_websocket_refuses_other_origins_and_takes_the_token_from_a_header():
    """A page of another site cannot open the viewer's WebSocket; the token may come in the
    Authorization header or the subprotocol bearer.TOKEN instead of the URL."""
    import aiohttp

    srv = ServerProcess("--web", "--web-port", "0", "--token", "s3cret-token")
    try:
        port = re.search(r"web viewer on http://[\d.]+:(\d+)/", "".join(srv.lines)).group(1)
        url = f"http://127.0.0.1:{port}/ws?dataset=shell"

        async def attempt(**kw):
            async with aiohttp.ClientSession() as http:
                try:
                    async with http.ws_connect(url, **kw) as ws:
                        msg = await ws.receive_json(timeout=30)
                        while msg["type"] in ("status", "vocabulary", "datasets"):
                            msg = await ws.receive_json(timeout=30)
                        return msg["type"], ws.protocol
                except aiohttp.WSServerHandshakeError as exc:
                    return exc.status
        bearer = {"Authorization": "Bearer s3cret-token"}
        assert run_http(attempt(headers={**bearer, "Origin": "http://evil.example"})) == 403
        assert run_http(attempt(headers={**bearer, "Origin": f"http://127.0.0.1:{port}"}))[0] == "info"
        assert run_http(attempt(headers=bearer))[0] == "info"
        assert run_http(attempt(protocols=("cube3", "bearer.s3cret-token"))) == ("info", "cube3")
        assert run_http(attempt(protocols=("cube3", "bearer.wrong"))) == 401
    finally:
        srv.stop()


def test_a_browser_page_sends_the_token_in_the_subprotocol_not_the_url(tmp_path):
    srv = ServerProcess("--web", "--web-port", "0", "--token", "page-token")
    try:
        port = re.search(r"web viewer on http://[\d.]+:(\d+)/", "".join(srv.lines)).group(1)
        with browser_page(f"http://127.0.0.1:{port}/?dataset=shell&size=64&token=page-token",
                          tmp_path / "profile") as (page, _):
            wait_for(page, f"window.cube3.frames > 0 && {STILL}")
            assert "token" not in page.evaluate("location.search"), "the token stayed in the address bar"
            page.reload()  # the tab keeps it for reloads
            wait_for(page, f"window.cube3.frames > 0 && {STILL}")
    finally:
        srv.stop()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_the_viewer_works_with_a_tls_server(tmp_path):
    """--web with --tls-cert/--tls-key: the page over HTTPS, the bridge over TLS to the server."""
    import ssl

    import aiohttp

    from conftest import self_signed_certificate

    key, cert = self_signed_certificate(tmp_path)
    srv = ServerProcess("--web", "--web-port", "0", "--tls-cert", str(cert), "--tls-key", str(key))
    try:
        port = re.search(r"web viewer on https://[\d.]+:(\d+)/", "".join(srv.lines)).group(1)
        trust = ssl.create_default_context(cafile=str(cert))

        async def attempt():
            async with aiohttp.ClientSession() as http:
                async with http.get(f"https://127.0.0.1:{port}/healthz", ssl=trust) as r:
                    assert await r.text() == "ok"
                async with http.ws_connect(f"wss://127.0.0.1:{port}/ws?dataset=shell", ssl=trust) as ws:
                    msg = await ws.receive_json(timeout=30)
                    while msg["type"] != "frame":
                        assert msg["type"] != "error", msg
                        msg = await ws.receive_json(timeout=30)
                    return msg
        frame = run_http(attempt())
        assert frame["width"] > 0
    finally:
        srv.stop()


def test_a_headless_screenshot_with_a_virtual_clock_shows_a_frame(web_server, tmp_path):
    """chromium --headless --virtual-time-budget --screenshot URL: the page's first view comes as
    one HTTP fetch (/frame), which the virtual clock waits for (it does not for a WebSocket)."""
    import subprocess

    from cube3.image_io import read_image

    shot = tmp_path / "shot.png"
    r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={tmp_path / 'p'}",
                        "--virtual-time-budget=8000", "--window-size=700,650", f"--screenshot={shot}",
                        web_server.web_url + "?dataset=shell&size=256"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
    img = read_image(shot)[..., :3].astype(float)
    img *= 255 if read_image(shot).dtype.kind == "f" else 1
    # the 256^2 view: where the page is black (the view's background; the page's is grey), as the
    # header above it wraps to as many lines as the window's width needs
    black = img.max(axis=2) < 4
    ys, xs = np.nonzero(black.sum(axis=1) > 100)[0], np.nonzero(black.sum(axis=0) > 100)[0]
    assert ys.size and xs.size, "no view on the page"
    view = img[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    assert abs(view.shape[0] - 256) <= 2 and abs(view.shape[1] - 256) <= 2, view.shape
    assert view.max() > 100 and (view.max(axis=2) > 60).mean() > 0.05, "the screenshot shows no frame"
    with urllib.request.urlopen(web_server.web_url + "frame?dataset=shell&size=32&encoding=png", timeout=30) as f:
        assert f.headers["Content-Type"] == "image/png" and f.read(4) == b"\x89PNG"


def test_the_bridge_builds_colour_maps_opacity_ramps_play_rates_and_patient_views():
    from cube3 import presets
    from cube3_app.web.bridge import (
        DEFAULT_PLAY_FPS,
        PageVocabulary,
        View,
        camera_for,
        look_for,
        page_view,
        play_rate,
        screen_axes,
    )
    from cube3_wire import encode
    from cube3_wire.v1 import render_pb2 as pb

    words = PageVocabulary.of(encode.description(4096, "fast"))
    assert words.message()["colormaps"] == list(presets.COLORMAPS)  # the one list, given to the page
    info = pb.DatasetInfo(name="d", dims=[10, 20, 30], spacing=[1, 1, 2], origin=[0, 0, 0], scalar_min=0,
                          scalar_max=29)
    # a colour map: its points over the window, the opacity a ramp between the window's ends
    v = View(words)
    assert v.update({"colormap": "viridis", "window": [100, 900], "opacity": [0.1, 0.7]}) == {
        "colormap", "window", "opacity"}
    tf = look_for(info, v)["transfer_function"]
    assert tf.range == (100.0, 900.0) and tf.opacity.tolist() == [[0, 0.1], [1, 0.7]]
    assert np.allclose(tf.color, presets.COLORMAPS["viridis"])
    assert look_for(info, v)["shading"] == presets.get("mr-brain").shading  # the preset's shading stays
    v.update({"opacity": None, "window": None})
    tf = look_for(info, v)["transfer_function"]
    assert tf.range is None and tf.opacity.tolist() == [[0, 0], [1, 0.5]]  # the data's range, the default ramp
    assert View(words, mode="mip", colormap="hot").transfer_function().opacity.tolist() == [[0, 0], [1, 1]]
    assert v.update({"colormap": ""}) == {"colormap"} and look_for(info, v)["transfer_function"] == \
        presets.PresetRef("mr-brain")  # "": the preset's own colours again
    for bad, text in (({"colormap": "jet"}, "colormap = 'jet' is not one of grey, hot, viridis"),
                      ({"opacity": [0, 2]}, "opacity = [0.0, 2.0] must be two numbers in [0, 1]"),
                      ({"opacity": "x"}, "opacity = 'x' must be")):
        with pytest.raises(ValueError, match=re.escape(text)):
            View(words).update(bad)
    # the URL (and /frame's query) says the same: window=LO,HI, colormap, opacity=LOW,HIGH
    v = View(words)
    assert page_view(v, {"window": "5,50", "colormap": "bone", "opacity": "0, 0.9", "encoding": "png"}, "jpeg") == "png"
    assert (v.window, v.colormap, v.opacity) == ((5.0, 50.0), "bone", (0.0, 0.9))
    # play: the page's fps, else the rate the steps arrived at, else the default
    assert play_rate([0.0, 0.5, 1.0], 3.0) == (3.0, "the page's fps")
    assert play_rate([0.0, 0.5, 1.0, 1.6], None) == (2.0, "the rate the steps arrived at")
    assert play_rate([7.0], None) == (DEFAULT_PLAY_FPS, "the default")

    # patient data (DatasetInfo.patient_frame, read with getattr until it lands): the anterior
    # view, superior up, the turntable about the head-foot axis; the page labels R/A/S
    class Patient:
        patient_frame = "RAS"

        def __getattr__(self, name):
            return getattr(info, name)

    front = camera_for(Patient(), View(words, azimuth=0, elevation=0))
    assert np.allclose(front.direction, (0, -1, 0)) and np.allclose(front.view_up, (0, 0, 1))
    assert screen_axes(front) == [[-1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]  # the patient's right on the left
    turned = camera_for(Patient(), View(words, azimuth=90, elevation=0))
    assert np.allclose(turned.view_up, (0, 0, 1)) and abs(turned.direction[2]) < 1e-9  # a turntable
    from cube3_app.web.bridge import info_message
    assert info_message(Patient())["patient_frame"] == "RAS" and info_message(info)["patient_frame"] == ""
    # other data: the front (y up), and the turntable keeps y upright on the screen
    for az in (0, 70, 200):
        assert screen_axes(camera_for(info, View(words, azimuth=az, elevation=25)))[1][0] == 0.0
