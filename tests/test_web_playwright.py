"""The browser viewer used as a person uses it, in Debian's headless Chromium driven by
playwright (never a downloaded browser: executable_path is Debian's chromium): pick a dataset
from the menu, change the window and the colour map and the opacity ramp (the frame changes),
drag (the view turns about the vertical: a turntable), press the screenshot button (a valid,
full-size PNG), play a recorded series, open a wrong dataset name (the message says so), and
keep working when the server is killed and started again on the same port."""
from __future__ import annotations

import io as _io
import json
import re
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ServerProcess
from test_web_viewer import CHROMIUM, STILL, browser_page, push_or_skip, screenshot, step_volume, wait_for

playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed "
                                                         "(scripts/setup_system.sh installs it)")
SIZE = 192


def web_url(srv: ServerProcess) -> str:
    m = re.search(r"web viewer on http://[\d.]+:(\d+)/", "".join(srv.lines))
    assert m, "".join(srv.lines)
    return f"http://127.0.0.1:{m.group(1)}/"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PNG, after checking its signature and its first chunk (IHDR)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", data[:8]
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13, kind
    return struct.unpack(">II", data[16:24])


def changed(page, gen: int, before: np.ndarray, what: str) -> np.ndarray:
    """Wait for the still frame of a newer generation; assert it differs from `before`."""
    wait_for(page, f"window.cube3.lastFrame.generation > {gen} && {STILL}")
    after = screenshot(page)
    assert np.abs(after - before).max() > 30, f"{what} did not change the frame"
    return after


def generation(page) -> int:
    return page.evaluate("window.cube3.lastFrame.generation")


@pytest.fixture
def viewer_server():
    srv = ServerProcess("--web", "--web-port", "0")
    srv.web_url = web_url(srv)
    yield srv
    srv.stop()


def test_a_user_picks_a_dataset_turns_it_colours_it_and_saves_a_screenshot(viewer_server, tmp_path):
    from PIL import Image

    from cube3_client import Client

    with Client(viewer_server.address, client_name="test uploader") as c:
        c.upload_volume("ball", step_volume(0), scalar_range=(0, 1200), publish=True)
        # the bare URL: no dataset 'live' on this server, so the page says so and offers the menu
        with browser_page(viewer_server.web_url + f"?size={SIZE}", tmp_path / "profile") as (page, _):
            wait_for(page, "document.querySelectorAll('#datasets option').length >= 3")
            assert "no dataset 'live' on this server" in page.inner_text("#status")
            with page.expect_navigation():
                page.select_option("#datasets", "ball")
            assert "dataset=ball" in page.url and f"size={SIZE}" in page.url
            wait_for(page, f"window.cube3.frames > 0 && {STILL} && window.cube3.info.dataset === 'ball'")
            first = screenshot(page)
            assert first.shape[:2] == (SIZE, SIZE) and first.max() > 120, "the view is blank"

            # window / level: two numbers
            gen = generation(page)
            page.fill("#lo", "0")
            page.fill("#hi", "400")
            page.dispatch_event("#hi", "change")
            windowed = changed(page, gen, first, "the window")

            # the colour maps come from the bridge (cube3.presets.COLORMAPS), after the preset's own
            from cube3.presets import COLORMAPS

            maps = page.eval_on_selector_all("#colormap option", "os => os.map(o => o.value)")
            assert maps == ["", *COLORMAPS], maps
            assert page.is_disabled("#op-lo"), "the preset's own colours have their own opacity"
            gen = generation(page)
            page.select_option("#colormap", "viridis")
            coloured = changed(page, gen, windowed, "the colour map")
            def green_over_red(img):  # viridis: green above red but at its top; mr-brain: warm
                lit = img.max(axis=2) > 60
                return float((img[..., 1] - img[..., 0])[lit].mean())
            assert green_over_red(windowed) < 0 < 5 < green_over_red(coloured), "viridis does not look like viridis"

            # the opacity ramp: nearly transparent at the window's high end dims the picture
            assert not page.is_disabled("#op-lo")
            gen = generation(page)
            page.fill("#op-lo", "0")
            page.fill("#op-hi", "0.04")
            page.dispatch_event("#op-hi", "change")
            opaque = changed(page, gen, coloured, "the opacity ramp")
            assert opaque.mean() < 0.8 * coloured.mean(), "a fainter opacity ramp did not dim the picture"

            # drag horizontally: a turntable about the vertical; the marker's y axis stays upright
            box = page.locator("#view").bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            azimuth = page.evaluate("window.cube3.view.azimuth")
            elevation = page.evaluate("window.cube3.view.elevation")
            up_before = page.evaluate("window.cube3.axes[1]")
            gen = generation(page)
            page.mouse.move(cx - 60, cy)
            page.mouse.down()
            for k in range(1, 13):
                page.mouse.move(cx - 60 + 10 * k, cy)
            page.mouse.up()
            turned = changed(page, gen, opaque, "a horizontal drag")
            assert page.evaluate("window.cube3.view.azimuth") < azimuth - 40
            assert page.evaluate("window.cube3.view.elevation") == elevation
            up = page.evaluate("window.cube3.axes[1]")
            assert abs(up[0]) < 1e-3 and up[1] > 0.5 and abs(up[1] - up_before[1]) < 1e-3, (up_before, up)
            assert page.evaluate("window.cube3.axisLabels")[1][0] == "y"

            # the screenshot button: the full-size PNG still of this view, not the stream's JPEG
            assert page.evaluate("window.cube3.lastFrame.format") == "jpeg"
            with page.expect_download() as dl:
                page.click("#screenshot")
            path = tmp_path / dl.value.suggested_filename
            dl.value.save_as(str(path))
            data = path.read_bytes()
            assert path.suffix == ".png" and png_size(data) == (SIZE, SIZE)
            rgba = np.asarray(Image.open(_io.BytesIO(data)).convert("RGBA")).astype(np.float64)
            assert rgba.shape == (SIZE, SIZE, 4) and rgba[..., 3].max() > 100
            shot = rgba[..., :3] * rgba[..., 3:] / 255.0  # PNG's straight alpha, over black as on screen
            # the same picture as on screen (the screen's is a JPEG of the same still)
            assert np.abs(shot - turned).mean() < 6, np.abs(shot - turned).mean()
            assert page.evaluate("window.cube3.screenshots.length") == 1


def test_a_wrong_dataset_name_says_so(viewer_server, tmp_path):
    with browser_page(viewer_server.web_url + "?dataset=no-such-scan&size=64", tmp_path / "profile") as (page, _):
        wait_for(page, "window.cube3.missing !== undefined")
        text = page.inner_text("#status")
        assert text.startswith("no dataset 'no-such-scan' on this server (it has: ") and "shell" in text, text
        assert "pick one from the menu" in text
        names = page.eval_on_selector_all("#datasets option", "os => os.map(o => o.value)")
        assert names[0] == "" and "shell" in names, names
        assert page.evaluate("window.cube3.frames") == 0
        assert not page.evaluate("window.cube3.firstFrame"), "a frame for a dataset that does not exist"


def test_patient_data_get_anatomical_labels_on_the_marker(viewer_server, tmp_path):
    """A dataset whose info says patient_frame "RAS" (world x, y, z = Right, Anterior, Superior)
    gets R/L, A/P, S/I on the marker instead of x, y, z. Until DatasetInfo carries the field,
    the bridge's info message is given it on its way to the page (a routed WebSocket)."""
    def as_patient(route):
        server = route.connect_to_server()

        def to_page(message):
            if isinstance(message, str) and json.loads(message)["type"] == "info":
                message = json.dumps({**json.loads(message), "patient_frame": "RAS"})
            route.send(message)
        server.on_message(to_page)

    def route(page):
        page.route_web_socket(re.compile(r"/ws\?"), as_patient)

    url = viewer_server.web_url + "?dataset=shell&size=96"
    with browser_page(url, tmp_path / "profile", before=route) as (page, _):
        wait_for(page, f"window.cube3.frames > 0 && {STILL} && window.cube3.patientFrame === 'RAS'")
        assert page.evaluate("window.cube3.axisLabels") == [["R", "L"], ["A", "P"], ["S", "I"]]
        assert "Anterior" in page.get_attribute("#axes", "title")
        # the marker's pixels: red (R and L) on both sides of the centre
        png = page.locator("#axes").screenshot()
        from PIL import Image

        marker = np.asarray(Image.open(_io.BytesIO(png)).convert("RGB")).astype(np.int16)
        assert ((marker[..., 0] - marker[..., 1]) > 80).sum() > 10, "no red axis drawn"


def test_play_and_pause_a_recorded_series(viewer_server, tmp_path):
    push_or_skip(viewer_server.address, [0])
    from test_web_viewer import push_steps

    push_steps(viewer_server.address, [1, 2])
    with browser_page(viewer_server.web_url + "?dataset=live&size=96&fps=4", tmp_path / "profile") as (page, _):
        wait_for(page, f"window.cube3.frames > 0 && window.cube3.steps.length === 3 && {STILL}")
        assert not page.is_disabled("#play")
        page.evaluate("window.seen = new Set(); setInterval(() => window.seen.add(window.cube3.timeStep), 20)")
        page.click("#play")
        wait_for(page, "window.seen.size === 3", 30)  # every step shown, in a loop
        assert page.inner_text("#play") == "pause"
        assert page.evaluate("window.cube3.playFps") == 4
        assert "the page's fps" in page.get_attribute("#play", "title")
        page.click("#play")
        time.sleep(1.0)
        step = page.evaluate("window.cube3.timeStep")
        time.sleep(1.0)
        assert page.evaluate("window.cube3.timeStep") == step, "pause did not stop the play"
        assert page.inner_text("#play") == "play"


def restart(srv: ServerProcess, *args: str) -> ServerProcess:
    """Kill the server (SIGKILL: no goodbye to its clients) and start it again, same ports."""
    srv.stop(signal.SIGKILL)
    deadline = time.monotonic() + 30
    while True:
        try:
            return ServerProcess(*args)
        except RuntimeError:  # the port not free yet
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def test_the_page_reconnects_when_the_server_restarts(tmp_path):
    args = ("--port", str(free_port()), "--web", "--web-port", str(free_port()))
    srv = ServerProcess(*args)
    try:
        url = web_url(srv) + f"?dataset=shell&size={SIZE}&azimuth=60"
        with browser_page(url, tmp_path / "profile") as (page, _):
            wait_for(page, f"window.cube3.frames > 0 && {STILL}")
            page.fill("#lo", "0")  # a view of the page's own, which the new connection must keep
            page.fill("#hi", "150")
            page.dispatch_event("#hi", "change")
            wait_for(page, f"window.cube3.lastFrame.generation > 0 && {STILL}")
            before = screenshot(page)
            frames = page.evaluate("window.cube3.frames")
            srv = restart(srv, *args)
            wait_for(page, "window.cube3.connections >= 2 || window.cube3.status === 'reconnecting'", 30)
            wait_for(page, f"window.cube3.connections >= 2 && window.cube3.frames > {frames} && {STILL}", 60)
            assert np.abs(screenshot(page) - before).mean() < 3, "the view after the reconnect is another"
            assert page.evaluate("window.cube3.status") == "streaming"
    finally:
        srv.stop()


def test_the_bridge_reconnects_when_the_server_behind_it_restarts(tmp_path):
    """python -m cube3_app.web --server HOST:PORT beside a server that restarts: the page stays
    connected to the bridge, which says "reconnecting" and streams again."""
    args = ("--port", str(free_port()))
    srv = ServerProcess(*args)
    proc = subprocess.Popen([sys.executable, "-m", "cube3_app.web", "--server", srv.address, "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()
        m = re.search(r"web viewer on http://[\d.]+:(\d+)/", line)
        assert m, line
        with browser_page(f"http://127.0.0.1:{m.group(1)}/?dataset=shell&size=96", tmp_path / "profile") as (page, _):
            wait_for(page, f"window.cube3.frames > 0 && {STILL}")
            frames = page.evaluate("window.cube3.frames")
            page.evaluate("window.said = []; new MutationObserver(() => window.said.push("
                          "document.getElementById('status').textContent))"
                          ".observe(document.getElementById('status'), {childList: true, subtree: true})")
            srv = restart(srv, *args)
            wait_for(page, "window.said.some(t => t.startsWith('reconnecting'))", 30)
            wait_for(page, f"window.cube3.frames > {frames} && {STILL} && window.cube3.status === 'streaming'", 60)
            assert page.evaluate("window.cube3.connections") == 1, "the page's own connection stayed open"
    finally:
        proc.terminate()
        proc.wait(20)
        proc.stdout.close()
        srv.stop()


def test_a_drag_gets_reduced_frames_at_the_target_rate_and_the_release_a_full_one(viewer_server, tmp_path):
    """?target_fps= reaches the server's level controller: while the user drags, the frames are
    reduced (each says its level, which the page shows); when the mouse stops, a full frame."""
    from cube3_client import Client

    rng = np.random.default_rng()
    dense = (rng.random((96, 96, 96)) * 60000).astype(np.uint16)  # costly: every sample counts
    with Client(viewer_server.address, client_name="test uploader") as c:
        c.upload_volume("dense", dense, publish=True)
        url = viewer_server.web_url + "?dataset=dense&size=320&target_fps=240"
        with browser_page(url, tmp_path / "profile") as (page, _):
            wait_for(page, f"window.cube3.frames > 0 && {STILL}")
            assert page.evaluate("window.cube3.lastFrame.level.stage") == "full"
            box = page.locator("#view").bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            levels = []
            page.mouse.move(cx - 80, cy)
            page.mouse.down()
            for k in range(1, 25):
                page.mouse.move(cx - 80 + 7 * k, cy)
                page.wait_for_timeout(30)
                levels.append(page.evaluate("window.cube3.lastFrame.level"))
            page.mouse.up()
            reduced = [lv for lv in levels if lv and lv["stage"] == "interactive"]
            assert reduced, levels
            assert min(lv["image_scale"] for lv in reduced) < 1.0, reduced
            wait_for(page, f"{STILL} && window.cube3.lastFrame.level.stage === 'full'")
            assert page.evaluate("window.cube3.lastFrame.width") == 320
            assert "full" in page.inner_text("#stats")
