"""`cube3 bench service`: the render service over loopback, against a real `cube3 serve` subprocess.

Measures (issue 6 targets in brackets):
  ingest      Acquire of 512^3 and 256^3 uint16 steps, from the first slab of the second step
              to the last acknowledgement (the first step, which creates the series, is not
              timed; every step recorded to OME-Zarr and fsynced, then committed)
              [>= 2 and >= 20 volumes/s]; once with the recording on disk, once on tmpfs;
              with the CPU seconds per GB of the server process and of this (client) process
  latency     camera update -> frame received through StreamFrames, 256^3 volume, 512^2 JPEG,
              full resolution (Interaction.scale = 1) [p95 <= 50 ms]; the same frame rendered
              in-process by cube3.Device and by VTK's vtkFixedPointVolumeRayCastMapper (the
              anchor) gives the ratios
  viewers     frames/s delivered to 1, 4 and 16 concurrent orbiting viewers (same volume, 512^2 JPEG)
  ghz         github.com/bojand/ghz load run against Render (64^3 'shell', 256^2 JPEG)
  fps         issue 18, a target frame rate: a continuous orbit (the next update as soon as each
              frame arrives) of a dense 512^3 uint16 volume at 512^2 [>= 30 frames/s received,
              update -> frame p95 <= 50 ms, the still after the orbit stops PSNR >= 45 dB against a
              unary Render within 500 ms of the last update]; dense 256^3 [>= 60 frames/s]; the
              1.17M-tet mesh [>= 10 frames/s]; a live 256^3 series acquired at 10 steps/s while
              one viewer orbits; 4 viewers orbiting the 512^3 [each >= 10 frames/s]
  h264        issue 18, the h264 stream encoding beside JPEG on the same orbit of a dense 256^3
              (fixed levels: steering frames at 256^2 and at 512^2, q50; stills 512^2 q85): bytes per
              frame, encode ms (the server's Frame.encode_ms), the still's PSNR against rgba8
Prints a table; writes JSON to bench/results/service-<time>.json. --quick: fewer steps/frames.
"""
from __future__ import annotations

import argparse
import asyncio
import functools
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


class Server:
    def __init__(self, record_dir: str, extra=()):
        cmd = [sys.executable, "-m", "cube3_app.cli", "serve", "--port", "0", "--drain", "0", "--grace", "1",
               "--record-dir", record_dir, "--max-session-mb", "8192", *extra]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert self.proc.stdout is not None, "stdout is a pipe"
        for line in self.proc.stdout:
            m = re.search(r"listening on [\d.]+:(\d+)", line)
            if m:
                self.address = f"127.0.0.1:{m.group(1)}"
                break
        else:
            raise RuntimeError("server did not start")

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values), q)) if len(values) else float("nan")


# ----------------------------------------------------------------------------- ingest
def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process pid, all its threads (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def ingest(address: str, n: int, steps: int, name: str, server_pid: int | None = None) -> dict:
    """Steps sent back to back; CPU seconds per GB of the server (server_pid) and of this
    client process: on a shared machine they say more than the wall-clock rate."""
    from cube3_client import AsyncClient
    from cube3_client.simulate import Heart

    gen = Heart(n)
    vols = [gen(t) for t in (0, 5)]  # generated up front: the scanner's own cost is not measured
    async with AsyncClient(address, timeout=120) as c:
        acq = c.acquire(name, vols[0].shape, np.uint16, scalar_range=(0, 65535))
        await acq.start()
        await acq.send_step(0, vols[0])  # the first step creates the series (not timed)
        await acq.next_ack()
        c0, s0 = time.process_time(), cpu_seconds(server_pid) if server_pid else 0.0
        t0 = time.perf_counter()
        for s in range(1, steps + 1):
            await acq.send_step(s, vols[s % 2])
        acks = await acq.finish()
        dt = time.perf_counter() - t0
        c1, s1 = time.process_time(), cpu_seconds(server_pid) if server_pid else 0.0
    assert [a.step for a in acks] == list(range(1, steps + 1)), [a.step for a in acks]
    nbytes = vols[0].nbytes
    gb = steps * nbytes / 1e9
    out = {"n": n, "steps": steps, "seconds": dt, "volumes_per_s": steps / dt, "MB_per_s": steps * nbytes / dt / 1e6,
           "record_ms_median": statistics.median(a.record_ms for a in acks),
           "receive_ms_median": statistics.median(a.receive_ms for a in acks),
           "client_cpu_s_per_GB": (c1 - c0) / gb, "load": os.getloadavg()[0]}
    if server_pid:
        out["server_cpu_s_per_GB"] = (s1 - s0) / gb
    return out


# ----------------------------------------------------------------------------- latency and viewers
def look():
    import cube3

    return cube3.TransferFunction(color=[(0, 0, 0, 0), (0.5, 1, 0.5, 0.2), (1, 1, 1, 1)],
                                  opacity=[(0, 0), (0.3, 0.02), (1, 0.3)])


# Every frame at full resolution and quality.
FULL = {"scale": 1.0, "quality": 85, "still_ms": 1, "sample_distance_scale": 1.0}


async def latency(address: str, dataset: str, bounds, size: int, updates: int, interaction=None,
                  in_still: bool = False) -> dict:
    """Camera update -> the frame answering it. interaction=None: the server's default (frames
    while the view changes at half resolution, JPEG q50; the full frame follows when it stops).
    in_still: each update is sent while the server renders the full-quality still frame: at
    still_ms (150, when the server starts it) + half its render time (the median of the still
    frames seen so far, which arrive only when an update came too late) after the previous
    update. 'landed' counts the updates with no still frame of the previous view received."""
    import cube3
    from cube3_client import AsyncClient

    cam = cube3.Camera.framing(bounds, azimuth=30, elevation=20)
    lat, render, encode, nbytes, sizes, still_render = [], [], [], [], [], []
    landed = 0
    still_s = ((interaction or {}).get("still_ms") or 150.0) / 1e3
    async with AsyncClient(address) as c:
        async with c.stream(dataset, cam, size, size, encoding="jpeg", quality=85, transfer_function=look(),
                            interaction=interaction) as s:
            await s.__anext__()
            if in_still:  # the still frame's render time at this size
                cam = cam.orbit(azimuth=3)
                await s.set_camera(cam)
                async for f in s:
                    if not f.interactive:
                        still_render.append(f.render_ms)
                        break
            t_prev = time.perf_counter()
            for _ in range(updates):
                if in_still:
                    await asyncio.sleep(max(0.0, t_prev + still_s + statistics.median(still_render) / 2e3
                                            - time.perf_counter()))
                cam = cam.orbit(azimuth=3)
                t0 = t_prev = time.perf_counter()
                gen = await s.set_camera(cam)
                saw_still = False
                async for f in s:
                    if not f.interactive and f.params_generation < gen:
                        saw_still = True
                        still_render.append(f.render_ms)
                    if f.params_generation >= gen:
                        break
                landed += not saw_still
                lat.append((f.received - t0) * 1e3)
                sizes.append(f.width)
                render.append(f.render_ms)
                encode.append(f.encode_ms)
                nbytes.append(len(f.data))
    out = {"size": size, "updates": updates, "p50_ms": pct(lat, 50), "p95_ms": pct(lat, 95),
           "render_ms_median": statistics.median(render), "encode_ms_median": statistics.median(encode),
           "frame_kB_median": statistics.median(nbytes) / 1e3, "frame_width_median": statistics.median(sizes)}
    if in_still:
        out.update(landed=landed, still_render_ms_median=statistics.median(still_render))
    return out


async def viewers(address: str, dataset: str, bounds, size: int, count: int, seconds: float) -> dict:
    import cube3
    from cube3_client import AsyncClient

    async def one(k: int, counts: list, stop: float):
        cam = cube3.Camera.framing(bounds, azimuth=10 * k, elevation=20)
        async with AsyncClient(address) as c:
            async with c.stream(dataset, cam, size, size, encoding="jpeg", quality=85, transfer_function=look(),
                                interaction=FULL) as s:
                async for f in s:
                    if f.received >= stop:
                        break
                    if f.received >= stop - seconds:
                        counts[k] += 1
                    cam = cam.orbit(azimuth=2)
                    await s.set_camera(cam)

    counts = [0] * count
    stop = time.perf_counter() + seconds + 1.0  # 1 s warm-up not counted
    await asyncio.gather(*(one(k, counts, stop) for k in range(count)))
    return {"viewers": count, "seconds": seconds, "frames_per_s_total": sum(counts) / seconds,
            "frames_per_s_min_viewer": min(counts) / seconds, "frames_per_s_mean_viewer": sum(counts) / count / seconds}


def local_render(data, bounds, size: int, views: int, vtk_ok: bool) -> dict:
    """The same frames in-process (cube3.Device) and with VTK (the anchor)."""
    import cube3

    dev = cube3.Device()
    vol = dev.load_volume(data, scalar_range=(0, 65535))
    cams = [cube3.Camera.framing(bounds, azimuth=30 + 3 * k, elevation=20) for k in range(views)]
    tf = look()
    dev.render(vol, cams[0], size, size, transfer_function=tf)
    t = []
    for cam in cams:
        t0 = time.perf_counter()
        dev.render(vol, cam, size, size, transfer_function=tf)
        t.append((time.perf_counter() - t0) * 1e3)
    out: dict[str, float | str] = {"device_ms_median": statistics.median(t)}
    if vtk_ok:
        try:
            from cube3_bench.volume import VtkRenderer

            vr = VtkRenderer(data, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), size, os.cpu_count() or 1)
            vr.configure(tf, 0, 65535, "composite", 1.0)
            vr.render(cams[0])
            out["vtk_ms_median"] = 1e3 * statistics.median(vr.render(c) for c in cams)
            vr.close()
        except Exception as exc:  # the anchor is optional on machines without offscreen GL
            out["vtk_error"] = str(exc)
    return out


# ----------------------------------------------------------------------------- fps (issue 18)
def dense_volume(n: int) -> np.ndarray:
    """A volume with no empty space: smooth waves along each axis over the whole uint16 range."""
    x = np.linspace(0, 6 * np.pi, n, dtype=np.float32)
    a, b, c = np.sin(x), np.cos(1.3 * x), np.sin(0.7 * x + 1)
    v = np.empty((n, n, n), np.float32)
    np.add(a[:, None, None], b[None, :, None], out=v)
    v += c[None, None, :]
    v *= 65535 / 6.0
    v += 32767.5
    return v.astype(np.uint16)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


async def orbit(address: str, dataset: str, bounds, size: int, updates: int, target_fps: float,
                live: bool = False, tf=None, k: int = 0) -> dict:
    """A continuous orbit: the next camera update as soon as each frame arrives, `updates` of
    them; then the view stops and the full-quality still (PNG) is awaited and compared with a
    unary Render of the same view."""
    import cube3
    from cube3_client import AsyncClient
    from cube3_client.stats import by_level

    cam = cube3.Camera.framing(bounds, azimuth=30 + 10 * k, elevation=20)
    params = dict(encoding="png", transfer_function=tf if tf is not None else look())
    sent: dict[int, float] = {}
    frames = []
    async with AsyncClient(address, timeout=300) as c:
        async with c.stream(dataset, cam, size, size, target_fps=target_fps, **params) as s:
            await s.__anext__()
            t0 = time.perf_counter()
            cam = cam.orbit(azimuth=2)
            gen = await s.set_camera(cam)
            sent[gen] = t0
            async for f in s:
                frames.append(f)
                if gen and f.params_generation < gen:
                    continue  # a frame of an earlier view (a live step): no new update for it
                if gen == updates:
                    if f.level is not None and f.level.stage >= 2 and f.params_generation == gen:
                        break  # the still frame of the last view
                    continue
                cam = cam.orbit(azimuth=2)
                gen = await s.set_camera(cam)
                sent[gen] = time.perf_counter()
            still = frames[-1]
        ref = None if live else await c.render(dataset, cam, size, size, **params)
    orbit_frames = [f for f in frames if f.interactive]
    last_inter = max((f.received for f in orbit_frames), default=t0)
    lat = [(f.received - sent[u]) * 1e3 for f in frames for u in f.update_ids if u in sent]
    out = {"dataset": dataset, "size": size, "updates": updates, "target_fps": target_fps,
           "frames": len(orbit_frames), "frames_per_s": len(orbit_frames) / max(1e-9, last_inter - t0),
           "p50_ms": pct(lat, 50), "p95_ms": pct(lat, 95),
           "still_ms_after_last_update": (still.received - sent[updates]) * 1e3,
           "still_stage": still.level.name if still.level else "?",
           "interactive_width_median": statistics.median(f.width for f in orbit_frames) if orbit_frames else 0,
           "interactive_kB_median": statistics.median(len(f.data) for f in orbit_frames) / 1e3 if orbit_frames else 0,
           "still_kB": len(still.data) / 1e3, "still_render_ms": still.render_ms, "still_encode_ms": still.encode_ms,
           "levels": by_level(frames, sent)}
    if ref is not None:
        out["still_psnr_db"] = psnr(still.image()[..., :4], ref.image()[..., :4])
    return out


async def orbit_live(address: str, size: int, updates: int, n: int = 256, rate: float = 10.0) -> dict:
    """One viewer orbits a live series while a producer acquires n^3 steps at `rate` steps/s."""
    from cube3_client import AsyncClient
    from cube3_client.simulate import Heart

    gen = Heart(n)
    vols = [gen(t) for t in range(4)]
    stop = asyncio.Event()
    sent_steps = []

    async def produce(acq):
        step = 1
        t_next = time.perf_counter()
        while not stop.is_set():
            await acq.send_step(step, vols[step % 4])
            sent_steps.append(step)
            step += 1
            t_next += 1 / rate
            await asyncio.sleep(max(0.0, t_next - time.perf_counter()))

    async with AsyncClient(address, timeout=120) as c:
        acq = c.acquire("live256", vols[0].shape, np.uint16, scalar_range=(0, 65535))
        await acq.start()
        await acq.send_step(0, vols[0])
        await acq.next_ack()
        prod = asyncio.ensure_future(produce(acq))
        t0 = time.perf_counter()
        try:
            r = await orbit(address, "live256", (0, n - 1, 0, n - 1, 0, n - 1), size, updates, 30, live=True)
        finally:
            stop.set()
            await prod
            acks = await acq.finish()
        dt = time.perf_counter() - t0
    r["steps_acquired_per_s"] = len(sent_steps) / dt
    r["steps_acked"] = len(acks)
    return r


async def until_mesh_proxy(address: str, dataset: str, bounds, tf, timeout_s: float = 300) -> float:
    """Seconds until a stream's interactive frame of a mesh comes from its level of detail (the
    server builds it in the background after the upload; until then frames are projected)."""
    import cube3
    from cube3_client import AsyncClient

    t0 = time.perf_counter()
    cam = cube3.Camera.framing(bounds, azimuth=30, elevation=20)
    async with AsyncClient(address, timeout=timeout_s) as c:
        async with c.stream(dataset, cam, 128, 128, transfer_function=tf, interaction={"still_ms": 10_000}) as s:
            await s.__anext__()
            k = 1
            await s.set_camera(cam.orbit(azimuth=k))
            async for f in s:  # an update after each frame: the view keeps changing
                if f.interactive and f.level is not None and f.level.mesh_proxy:
                    return time.perf_counter() - t0
                if time.perf_counter() - t0 > timeout_s:
                    raise TimeoutError(f"no frame of {dataset!r} from its level of detail in {timeout_s:g} s")
                k += 1
                await s.set_camera(cam.orbit(azimuth=k))
    raise RuntimeError("the stream ended")


async def orbit_many(address: str, dataset: str, bounds, size: int, updates: int, viewers_n: int) -> list[dict]:
    return list(await asyncio.gather(*(orbit(address, dataset, bounds, size, updates, 30, k=k)
                                       for k in range(viewers_n))))


def fps_part(srv_address: str, q: bool, row, res: dict, volumes: bool = True) -> None:
    from cube3_client import Client

    owner = Client(srv_address, timeout=600)  # its session keeps the uploads alive
    out = res.setdefault("fps", {})
    updates = 60 if q else 200

    def report(name: str, r: dict, fps_target: float, still: bool = True):
        out[name] = r
        row(f"{name}: frames/s received (target_fps {r['target_fps']:g})",
            f"{r['frames_per_s']:.1f} ({r['frames']} frames, median {r['interactive_width_median']:.0f} px)",
            f">= {fps_target:g}", r["frames_per_s"] >= fps_target)
        row("  update -> frame p50 / p95", f"{r['p50_ms']:.1f} / {r['p95_ms']:.1f} ms",
            "p95 <= 50 ms" if name.startswith("512") else "", r["p95_ms"] <= 50 if name.startswith("512") else None)
        if still:
            ok = r.get("still_psnr_db", 0) >= 45 and r["still_ms_after_last_update"] <= 500
            row(f"  still ({r['still_stage']}) after the orbit: PSNR, ms after last update",
                f"{r.get('still_psnr_db', float('nan')):.1f} dB, {r['still_ms_after_last_update']:.0f} ms",
                ">= 45 dB, <= 500 ms", ok if name.startswith("512") else None)
        row("  bytes interactive (median) / still; still render + encode",
            f"{r['interactive_kB_median']:.1f} / {r['still_kB']:.1f} kB; {r['still_render_ms']:.0f} + "
            f"{r['still_encode_ms']:.1f} ms", "encode <= 10 ms", r["still_encode_ms"] <= 10)

    if volumes:
        for n, target, fps_target in ((512, 30, 30), (256, 60, 60)):
            owner.upload_volume(f"dense{n}", dense_volume(n), scalar_range=(0, 65535), publish=True)
            bounds = (0, n - 1, 0, n - 1, 0, n - 1)
            r = asyncio.run(orbit(srv_address, f"dense{n}", bounds, 512, updates, target))
            report(f"{n}^3 dense uint16, 512^2", r, fps_target)
        bounds512 = (0, 511, 0, 511, 0, 511)
        many = asyncio.run(orbit_many(srv_address, "dense512", bounds512, 512, updates // 2, 4))
        out["512_four_viewers"] = many
        low = min(r["frames_per_s"] for r in many)
        row("4 viewers orbiting 512^3: frames/s each (min; all)",
            f"{low:.1f}; " + " ".join(f"{r['frames_per_s']:.1f}" for r in many), ">= 10 each", low >= 10)
        row("  update -> frame p95 (worst viewer)", f"{max(r['p95_ms'] for r in many):.1f} ms", "", None)
        for name in ("dense512", "dense256"):  # room for the live series
            owner.delete_dataset(name)
        live = asyncio.run(orbit_live(srv_address, 512, updates))
        out["live256"] = live
        row("live 256^3 series at 10 steps/s + 1 orbiting viewer: frames/s",
            f"{live['frames_per_s']:.1f} (steps {live['steps_acquired_per_s']:.1f}/s)", ">= 30",
            live["frames_per_s"] >= 30)
        row("  update -> frame p50 / p95", f"{live['p50_ms']:.1f} / {live['p95_ms']:.1f} ms", "", None)
    try:
        import cube3
        from cube3_bench.mesh import COLOR, opacity_per_unit, tet_grid

        grid = tet_grid(1_170_000)
        info = owner.upload_mesh("mesh117", grid, publish=True)
        a = opacity_per_unit()
        tf = cube3.TransferFunction(color=[(0.0, *COLOR[0][1:]), (1.0, *COLOR[1][1:])], opacity=[(0, a), (1, a)])
        mb = tuple(info.bounds)
        out["mesh_lod_ready_s"] = asyncio.run(until_mesh_proxy(srv_address, "mesh117", mb, tf))
        row("  mesh level of detail ready after upload", f"{out['mesh_lod_ready_s']:.1f} s", "", None)
        r = asyncio.run(orbit(srv_address, "mesh117", mb, 512, updates, 30, tf=tf))
        r["mesh_proxy_frames"] = sum(lv["frames"] for lv in r["levels"] if " grid " in lv["level"])
        report(f"mesh {info.n_cells / 1e6:.2f}M cells, 512^2", r, 10)
    except Exception as exc:  # report, do not hide: the mesh part is 'if feasible'
        out["mesh_error"] = repr(exc)
        row("mesh 1.17M tets", f"failed: {exc!r}"[:34], ">= 10", False)
    owner.close()


# ----------------------------------------------------------------------------- ghz
def find_ghz() -> str | None:
    repo = Path(__file__).resolve().parents[1]
    for cand in (shutil.which("ghz"), os.path.join(os.environ.get("GOBIN", ""), "ghz"),
                 str(repo / "build" / "gobin" / "ghz"), os.path.expanduser("~/go/bin/ghz"), "/work/gobin/ghz"):
        if cand and os.access(cand, os.X_OK):
            return cand
    return None


def write_render_protoset(path: Path) -> Path:
    """render.proto's descriptors, compiled into the installed package, as a protoset file for ghz
    (the .proto files are not installed; and ghz's reflection asks for method symbols that
    Python's reflection service does not resolve: "Symbol not found: cube3.v1.RenderService.Render")."""
    from google.protobuf import descriptor_pb2

    from cube3_wire.v1 import render_pb2 as pb

    fds = descriptor_pb2.FileDescriptorSet()
    pb.DESCRIPTOR.CopyToProto(fds.file.add())
    path.write_bytes(fds.SerializeToString())
    return path


def ghz_run(address: str, total: int, concurrency: int) -> dict:
    import grpc

    from cube3_wire.v1 import render_pb2 as pb, render_pb2_grpc

    exe = find_ghz()
    if exe is None:
        return {"error": "ghz not installed (make tools: go install github.com/bojand/ghz/cmd/ghz@v0.120.0)"}
    with grpc.insecure_channel(address) as ch:
        sid = render_pb2_grpc.RenderServiceStub(ch).OpenSession(pb.OpenSessionRequest(client_name="ghz"),
                                                                timeout=10).session_id
    body = {"session_id": sid, "dataset": "shell", "params": {
        "camera": {"position": [140, 90, 200], "focal_point": [31.5, 31.5, 31.5], "view_up": [0, 1, 0]},
        "width": 256, "height": 256, "transfer_function": {"preset": "ramp"},
        "encoding": {"format": "FORMAT_JPEG", "quality": 85}}}
    with tempfile.TemporaryDirectory(prefix="cube3-ghz-") as tmp:
        protoset = write_render_protoset(Path(tmp) / "render.protoset")
        r = subprocess.run([exe, "--insecure", "--protoset", str(protoset),
                            "--call", "cube3.v1.RenderService.Render", "-d", json.dumps(body),
                            "-n", str(total), "-c", str(concurrency), "--timeout", "30s", "-O", "json", address],
                           capture_output=True, text=True, timeout=600)
    if r.returncode != 0 and not r.stdout.strip():
        return {"error": r.stderr.strip()[-500:]}
    rep = json.loads(r.stdout)
    dist = {d["percentage"]: d["latency"] / 1e6 for d in rep.get("latencyDistribution") or []}
    return {"requests": total, "concurrency": concurrency, "rps": rep["rps"], "average_ms": rep["average"] / 1e6,
            "p50_ms": dist.get(50), "p99_ms": dist.get(99), "status": rep.get("statusCodeDistribution"),
            "errors": rep.get("errorDistribution") or {}}


def engine_version() -> str:
    """The fast engine measured: the last commit touching its code (core_cpp/src/engines and
    core_cpp/src/fast), and its SIMD width."""
    import cube3

    dev = cube3.Device(threads=1)
    vol = dev.load_volume(np.zeros((8, 8, 8), np.float32))
    dev.render(vol, cube3.Camera.framing(vol.bounds), 8, 8)
    lanes = int(dev.stats().get("simd_lanes", 1))
    repo = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(repo), "log", "-1", "--format=%h", "--",
                                 "core_cpp/src/engines", "core_cpp/src/fast"],
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        commit = ""
    return f"fast engine {commit or '(installed)'} ({lanes}-ray SIMD packets)"


# ----------------------------------------------------------------------------- main
# ----------------------------------------------------------------------------- h264 against JPEG
async def codec_orbit(address: str, dataset: str, bounds, size: int, encoding: str, scale: float, updates: int,
                      stills: int) -> dict:
    """One orbit in one encoding: `updates` camera updates (each as soon as the frame before
    arrives) in `stills` segments, each segment ending in its still frame. Fixed levels (no
    target frame rate), so JPEG and h264 get the same frames: steering frames at `scale` x
    size, quality 50, full sampling; stills at size, quality 85. The last still is compared
    with a unary rgba8 Render (premultiplied RGBA8, over black as both codecs' pixels)."""
    import cube3
    from cube3_client import AsyncClient

    cam = cube3.Camera.framing(bounds, azimuth=30, elevation=20)
    inter: list = []
    still: list = []
    per = max(1, updates // stills)
    async with AsyncClient(address, timeout=300) as c:
        async with c.stream(dataset, cam, size, size, encoding=encoding, quality=85, transfer_function=look(),
                            target_fps=0, interaction={"scale": scale, "quality": 50, "still_ms": 100,
                                                       "sample_distance_scale": 1.0}) as s:
            still.append(await s.__anext__())
            k = 0
            for _ in range(stills):
                for _ in range(per):
                    k += 1
                    cam_k = cam.orbit(azimuth=2 * k)
                    gen = await s.set_camera(cam_k)
                    f = await s.__anext__()
                    (inter if f.interactive else still).append(f)
                async for f in s:
                    (inter if f.interactive else still).append(f)
                    if not f.interactive and f.params_generation == gen:
                        break
        ref = await c.render(dataset, cam_k, size, size, encoding="rgba8", transfer_function=look())

    def summary(frames):
        kb = [len(f.data) / 1e3 for f in frames]
        return {"frames": len(frames), "kB_mean": statistics.fmean(kb), "kB_median": statistics.median(kb),
                "encode_ms_median": statistics.median(f.encode_ms for f in frames),
                "encode_ms_p95": pct([f.encode_ms for f in frames], 95),
                "render_ms_median": statistics.median(f.render_ms for f in frames),
                "width": frames[0].width}

    out = {"dataset": dataset, "size": size, "encoding": encoding, "scale": scale,
           "interactive": summary(inter), "still": summary(still),
           "still_psnr_db": psnr(still[-1].image()[..., :3], ref.image()[..., :3])}
    if encoding == "h264":
        from cube3.h264 import is_key_frame

        p_frames = [f for f in inter if not is_key_frame(f.data)]
        out["interactive_p_frames"] = summary(p_frames) if p_frames else {}
        out["interactive_key_frames"] = len(inter) - len(p_frames)
    return out


def h264_part(srv_address: str, q: bool, row, res: dict) -> None:
    """h264 beside JPEG on the same orbits: bytes per frame, encode ms, the still's PSNR."""
    from cube3_client import Client

    owner = Client(srv_address, timeout=600)
    owner.upload_volume("dense256", dense_volume(256), scalar_range=(0, 65535), publish=True)
    out = res.setdefault("h264", [])
    updates, stills = (40, 2) if q else (120, 4)
    for name, scale in (("256^3 dense, 512^2 stills, steering 256^2", 0.5),
                        ("256^3 dense, 512^2 stills, steering 512^2", 1.0)):
        runs = {e: asyncio.run(codec_orbit(srv_address, "dense256", (0, 255, 0, 255, 0, 255), 512, e, scale,
                                           updates, stills)) for e in ("jpeg", "h264")}
        out.append(runs)
        j, h = runs["jpeg"], runs["h264"]
        row(f"{name}: kB/frame mean (median), JPEG -> h264",
            f"{j['interactive']['kB_mean']:.1f} ({j['interactive']['kB_median']:.1f}) -> "
            f"{h['interactive']['kB_mean']:.1f} ({h['interactive']['kB_median']:.1f})", "report", None)
        pf = h.get("interactive_p_frames") or {}
        row(f"  steering encode ms median / p95, JPEG -> h264 ({h['interactive_key_frames']} key of "
            f"{h['interactive']['frames']})",
            f"{j['interactive']['encode_ms_median']:.1f} / {j['interactive']['encode_ms_p95']:.1f} -> "
            f"{h['interactive']['encode_ms_median']:.1f} / {h['interactive']['encode_ms_p95']:.1f}", "report", None)
        if pf:
            row("  h264 P frames only: kB mean, encode ms median", f"{pf['kB_mean']:.1f}, {pf['encode_ms_median']:.1f}",
                "", None)
        row(f"  stills ({j['still']['frames']} / {h['still']['frames']}): kB, encode ms, PSNR vs rgba8",
            f"{j['still']['kB_median']:.1f} -> {h['still']['kB_median']:.1f} kB, "
            f"{j['still']['encode_ms_median']:.1f} -> {h['still']['encode_ms_median']:.1f} ms, "
            f"{j['still_psnr_db']:.1f} -> {h['still_psnr_db']:.1f} dB", "report", None)
    owner.delete_dataset("dense256")
    owner.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cube3 bench service", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="fewer steps, updates and seconds")
    p.add_argument("--no-vtk", action="store_true", help="skip the VTK anchor")
    p.add_argument("--no-ghz", action="store_true", help="skip the ghz load run")
    p.add_argument("--parts", default="ingest,latency,viewers,ghz,fps,h264",
                   help="comma-separated subset of ingest,latency,viewers,ghz,fps,h264 (default: all); "
                        "fps-mesh: only the mesh rows of fps")
    from cube3_server.recorder import COMPRESSIONS

    p.add_argument("--record-compression", choices=COMPRESSIONS, default="auto",
                   help="the server's --record-compression for the ingest runs (default auto, the "
                   "server's default; the heart's steps are mostly exact zeros: auto stores them as lz4-noshuffle)")
    p.add_argument("--disk-dir", default=None, help="folder for the on-disk recording (default: a temporary folder)")
    p.add_argument("--out", help="JSON path (default bench/results/service-<time>.json)")
    args = p.parse_args(argv)
    q = args.quick
    parts = set(args.parts.split(","))
    unknown = parts - {"ingest", "latency", "viewers", "ghz", "fps", "fps-mesh", "h264"}
    if unknown:
        p.error(f"--parts {args.parts!r}: unknown part(s) {', '.join(sorted(unknown))}")
    if "ghz" not in parts:
        args.no_ghz = True
    import cube3
    from cube3.process import keep_freed_memory
    from cube3_client.simulate import Heart

    keep_freed_memory()  # this process is the scanner: as `cube3 scan` does
    load = os.getloadavg()
    engine = engine_version()
    print(f"cube3 bench service: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, "
          f"cube3 {cube3.__version__}, {engine}", flush=True)
    rows = []
    res = {"args": vars(args), "load_before": load, "time": time.time(), "engine": engine}

    def row(measure, value, target, ok):
        rows.append((measure, value, target, "yes" if ok is True else "no" if ok is False else "-"))
        print(f"  {measure:<56} {value:<34} {target:<16} {rows[-1][3]}", flush=True)

    print(f"  {'measure':<56} {'measured':<34} {'target':<16} met")
    ingest_res = []
    tmpfs = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
    for where, base in (("disk", args.disk_dir), ("tmpfs", tmpfs)):
        if "ingest" not in parts or (where == "tmpfs" and base is None):
            continue
        with tempfile.TemporaryDirectory(prefix="cube3-bench-rec-", dir=base) as rec:
            srv = Server(rec, ["--record-compression", args.record_compression])
            try:
                for n, steps, target in ((512, 3 if q else 6, 2.0), (256, 10 if q else 30, 20.0)):
                    r = asyncio.run(ingest(srv.address, n, steps, f"ingest{n}", srv.proc.pid))
                    r["recording"] = where
                    r["record_compression"] = args.record_compression
                    ingest_res.append(r)
                    row(f"ingest {n}^3 uint16, recording on {where} ({args.record_compression})",
                        f"{r['volumes_per_s']:.2f} vol/s, {r['MB_per_s']:.0f} MB/s", f">= {target:g} vol/s",
                        r["volumes_per_s"] >= target)
                    row(f"  CPU s/GB server / client (load {r['load']:.1f})",
                        f"{r['server_cpu_s_per_GB']:.2f} / {r['client_cpu_s_per_GB']:.2f}", "", None)
            finally:
                srv.stop()
    res["ingest"] = ingest_res

    runs: list = []  # the parts that start a server of their own
    if parts & {"fps", "fps-mesh"}:
        runs.append(functools.partial(fps_part, volumes="fps" in parts))
    if "h264" in parts:
        runs.append(h264_part)
    for run in runs:
        with tempfile.TemporaryDirectory(prefix="cube3-bench-rec-") as rec:
            srv = Server(rec)
            try:
                run(srv.address, q, row, res)
            finally:
                srv.stop()
    if parts & {"latency", "viewers"} or not args.no_ghz:
        n, size = 256, 512
        data = Heart(n)(3)
        bounds = (0, n - 1, 0, n - 1, 0, n - 1)
        with tempfile.TemporaryDirectory(prefix="cube3-bench-rec-") as rec:
            srv = Server(rec)
            try:
                from cube3_client import Client

                owner = Client(srv.address, timeout=120)  # its session keeps the upload alive
                owner.upload_volume("vol256", data, scalar_range=(0, 65535))

                if "latency" in parts:
                    ilat = asyncio.run(latency(srv.address, "vol256", bounds, size, 20 if q else 80))
                    res["latency_interactive"] = ilat
                    row("camera -> frame, 256^3, 512^2 JPEG, steering: p50 / p95",
                        f"{ilat['p50_ms']:.1f} / {ilat['p95_ms']:.1f} ms", "p95 <= 50 ms", ilat["p95_ms"] <= 50)
                    row(f"  (frames while steering: {ilat['frame_width_median']:.0f}^2 q50) render / encode",
                        f"{ilat['render_ms_median']:.1f} / {ilat['encode_ms_median']:.1f} ms", "", None)
                    plat = asyncio.run(latency(srv.address, "vol256", bounds, size, 10 if q else 40, None, True))
                    res["latency_after_pause"] = plat
                    row(f"  same, each update landing in a still frame ({plat['landed']}/{plat['updates']} "
                        f"did; still {plat['still_render_ms_median']:.0f} ms): p50/p95",
                        f"{plat['p50_ms']:.1f} / {plat['p95_ms']:.1f} ms", "", None)
                    lat = asyncio.run(latency(srv.address, "vol256", bounds, size, 15 if q else 60, FULL))
                    loc = local_render(data, bounds, size, 3 if q else 8, not args.no_vtk)
                    lat.update(loc)
                    res["latency"] = lat
                    row("camera -> frame, full 512^2 q85 every frame: p50/p95",
                        f"{lat['p50_ms']:.1f} / {lat['p95_ms']:.1f} ms", "", None)
                    row("  of which server render / encode (median)",
                        f"{lat['render_ms_median']:.1f} / {lat['encode_ms_median']:.1f} ms", "", None)
                    row("  same frame in-process cube3.Device (median)", f"{loc['device_ms_median']:.1f} ms", "", None)
                    if "vtk_ms_median" in loc:
                        row("  same frame VTK FixedPointVolumeRayCast (median)",
                            f"{loc['vtk_ms_median']:.1f} ms (p50 ratio {lat['p50_ms'] / loc['vtk_ms_median']:.2f})", "",
                            None)
                    elif "vtk_error" in loc:
                        row("  VTK anchor", "failed: " + loc["vtk_error"][:30], "", None)
                if "viewers" in parts:
                    vres = []
                    for count in (1, 4, 16):
                        v = asyncio.run(viewers(srv.address, "vol256", bounds, size, count, 3.0 if q else 8.0))
                        vres.append(v)
                        row(f"frames/s to {count} orbiting viewer(s), 512^2 JPEG",
                            f"{v['frames_per_s_total']:.1f} total, {v['frames_per_s_min_viewer']:.2f} min/viewer",
                            "report", None)
                    res["viewers"] = vres
                if not args.no_ghz:
                    g = ghz_run(srv.address, 100 if q else 400, 4)
                    res["ghz"] = g
                    if "error" in g:
                        row("ghz Render (64^3 shell, 256^2 JPEG)", "not run: " + g["error"][:60], "report", None)
                    else:
                        row(f"ghz Render 64^3 shell 256^2 JPEG, n={g['requests']} c={g['concurrency']}",
                            f"{g['rps']:.1f} req/s, p50 {g['p50_ms']:.1f} p99 {g['p99_ms']:.1f} ms", "report", None)
                        row("  ghz status codes", json.dumps(g["status"]), "", None)
                owner.close()
            finally:
                srv.stop()
    res["rows"] = rows
    res["load_after"] = os.getloadavg()
    out = Path(args.out) if args.out else RESULTS / f"service-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=str))
    print(f"load average after {' '.join(f'{x:.2f}' for x in os.getloadavg())}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
