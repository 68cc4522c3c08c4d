"""`cube3 bench soak`: many sessions, viewers and scanners against one server on loopback.

For --duration seconds (bounded) the soak runs, all on 127.0.0.1:
  sessions   unary Render (64x64 PNG of the built-in 'shell') and GetDataset in a loop,
             each worker in its own session; every 20th call closes and reopens the session
  viewers    StreamFrames on a live series, steering the camera after every frame;
             latency = camera update sent -> the frame that answers it arrived
  scanners   Acquire 32^3 uint8 steps into their own series at --step-rate steps/s each;
             latency = step sent -> its acknowledgement (recorded, fsynced, visible)
and samples the server's RSS once a second. At the end every series' recorded steps are
compared with the acknowledged ones (nothing lost), and the table gives requests/s,
p50/p99 latency and errors per kind, and RSS over time (start, max, end, and the slope
over the second half, after warm-up). JSON goes to bench/results/soak.json.

With ghz installed (`make ghz`: go install github.com/bojand/ghz/cmd/ghz@v0.120.0) the
server is also loaded with ghz on Render for --ghz-seconds, and its figures are added.
There is no VTK anchor here: this measures the service, not a renderer.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import pathlib
import re
import subprocess
import sys
import tempfile
import time

import numpy as np


def percentile(xs, q):
    return float(np.percentile(np.asarray(xs, float), q)) if xs else float("nan")


class Stats:
    def __init__(self):
        self.lat: dict[str, list[float]] = {}
        self.errors: dict[str, dict[str, int]] = {}

    def ok(self, kind: str, seconds: float) -> None:
        self.lat.setdefault(kind, []).append(seconds * 1e3)

    def error(self, kind: str, exc: BaseException) -> None:
        code = getattr(exc, "code", None)
        name = code().name if callable(code) else type(exc).__name__
        self.errors.setdefault(kind, {}).setdefault(name, 0)
        self.errors[kind][name] += 1


def rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def start_server(record_dir: str) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "cube3_app.cli", "serve", "--host", "127.0.0.1", "--port", "0", "--grace", "2",
           "--drain", "0", "--record-dir", record_dir, "--max-sessions", "1024"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = proc.stdout
    assert out is not None, "stdout is a pipe"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = out.readline()
        if not line:
            break
        m = re.search(r"listening on [\d.]+:(\d+)", line)
        if m:
            # Keep draining its log so the pipe never fills.
            import threading

            threading.Thread(target=lambda: [None for _ in out], daemon=True).start()
            return proc, f"127.0.0.1:{m.group(1)}"
    proc.kill()
    raise RuntimeError("the server did not start")


def camera(angle: float):
    import cube3

    return cube3.Camera.framing((0, 31, 0, 31, 0, 31), azimuth=angle, elevation=20)


async def session_worker(address, stats: Stats, stop: float, wid: int):
    import cube3
    from cube3_client import AsyncClient

    cam = cube3.Camera.framing((0, 63, 0, 63, 0, 63), azimuth=wid * 17)
    n = 0
    while time.monotonic() < stop:
        async with AsyncClient(address, timeout=60, client_name=f"soak-s{wid}") as c:
            for _ in range(20):
                if time.monotonic() >= stop:
                    break
                t = time.perf_counter()
                try:
                    f = await c.render("shell", cam, 64, 64, mode="mip", encoding="png")
                    assert f.width == 64
                    stats.ok("Render", time.perf_counter() - t)
                except Exception as exc:  # counted
                    stats.error("Render", exc)
                t = time.perf_counter()
                try:
                    await c.get_dataset("shell")
                    stats.ok("GetDataset", time.perf_counter() - t)
                except Exception as exc:
                    stats.error("GetDataset", exc)
                n += 1
        stats.ok("session open/close", 0.0)


async def scanner(address, stats: Stats, stop: float, sid: int, rate: float, acked: dict):
    from cube3_client import AsyncClient

    name = f"soak-series-{sid}"
    acked[name] = []
    async with AsyncClient(address, timeout=60, client_name=f"soak-scan{sid}") as c:
        acq = c.acquire(name, (32, 32, 32), np.uint8, scalar_range=(0, 255))
        await acq.start()
        step = 0
        t_next = time.monotonic()
        rng = np.random.default_rng()
        while time.monotonic() < stop:
            vol = rng.integers(0, 256, (32, 32, 32), dtype=np.uint8)
            t = time.perf_counter()
            try:
                await acq.send_step(step, vol, slabs=2)
                ack = await acq.next_ack(120)
                if ack is None:
                    raise acq.error or RuntimeError("Acquire ended")
                acked[name].append(ack.step)
                stats.ok("Acquire step", time.perf_counter() - t)
            except Exception as exc:
                stats.error("Acquire step", exc)
                return
            step += 1
            t_next += 1.0 / rate
            await asyncio.sleep(max(0.0, t_next - time.monotonic()))
        await acq.finish()


async def viewer(address, stats: Stats, stop: float, vid: int, dataset: str):
    from cube3_client import AsyncClient

    async with AsyncClient(address, timeout=60, client_name=f"soak-v{vid}") as c:
        try:
            async with c.stream(dataset, camera(vid * 10), 96, 96, wait=60, mode="mip", encoding="jpeg") as s:
                sent: dict[int, float] = {}
                angle = vid * 10.0
                async for f in s:
                    now = time.perf_counter()
                    if f.params_generation in sent:
                        stats.ok("StreamFrames update->frame", now - sent.pop(f.params_generation))
                    stats.ok("StreamFrames frame", 0.0)
                    if time.monotonic() >= stop:
                        break
                    angle += 3
                    g = await s.set_camera(camera(angle))
                    sent[g] = time.perf_counter()
                    for k in [k for k in sent if k < f.params_generation]:
                        sent.pop(k)  # superseded updates (latest wins): no frame answers them
        except Exception as exc:
            stats.error("StreamFrames", exc)


def run_ghz(address: str, seconds: float, concurrency: int, session: str) -> dict | None:
    from google.protobuf import json_format

    from cube3_wire.encode import render_params

    from .service import find_ghz, write_render_protoset

    ghz = find_ghz()
    if ghz is None:
        return None
    import cube3
    from cube3_wire.v1 import render_pb2 as pb

    req = pb.RenderRequest(session_id=session, dataset="shell", params=render_params(
        cube3.Camera.framing((0, 63, 0, 63, 0, 63)), 64, 64, mode="mip", encoding="png"))
    with tempfile.TemporaryDirectory(prefix="cube3-ghz-") as tmp:
        protoset = write_render_protoset(pathlib.Path(tmp) / "render.protoset")
        cmd = [ghz, "--insecure", "--protoset", str(protoset),
               "--call", "cube3.v1.RenderService/Render", "-d", json_format.MessageToJson(req), "-z", f"{seconds}s",
               "-c", str(concurrency), "--connections", "2", "--format", "json", address]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 120)
    if p.returncode != 0 and not p.stdout:
        return {"error": p.stderr[-500:]}
    r = json.loads(p.stdout)
    lat = {d["percentage"]: d["latency"] / 1e6 for d in r.get("latencyDistribution") or []}
    # ghz -z closes its connections when the time is up, cutting the calls then in flight
    # (one per concurrent worker): those are the client's own, not the server's errors.
    own = sum(n for e, n in (r.get("errorDistribution") or {}).items() if "use of closed network connection" in e)
    failed = sum(n for code, n in (r.get("statusCodeDistribution") or {}).items() if code != "OK")
    return {"server_errors": failed - own, "cut_by_ghz_stop": own,
            "count": r["count"], "rps": r["rps"], "p50_ms": lat.get(50), "p99_ms": lat.get(99),
            "status": r.get("statusCodeDistribution"), "errors": r.get("errorDistribution"),
            "concurrency": concurrency, "seconds": seconds}


async def soak(address: str, pid: int, args) -> dict:
    from cube3_client import AsyncClient

    stats = Stats()
    acked: dict[str, list[int]] = {}
    t0 = time.monotonic()
    stop = t0 + args.duration
    rss: list[tuple[float, float]] = [(0.0, rss_mib(pid))]

    async def sample():
        while time.monotonic() < stop + 2:
            await asyncio.sleep(1.0)
            rss.append((time.monotonic() - t0, rss_mib(pid)))

    tasks = [asyncio.create_task(sample())]
    tasks += [asyncio.create_task(scanner(address, stats, stop, i, args.step_rate, acked))
              for i in range(args.scanners)]
    tasks += [asyncio.create_task(session_worker(address, stats, stop, i)) for i in range(args.sessions)]
    tasks += [asyncio.create_task(viewer(address, stats, stop, i, f"soak-series-{i % max(1, args.scanners)}"))
              for i in range(args.viewers)]
    await asyncio.gather(*tasks)
    elapsed = time.monotonic() - t0
    lost = {}
    async with AsyncClient(address, timeout=60) as c:
        for name, steps in acked.items():
            info = await c.get_dataset(name)
            missing = sorted(set(steps) - set(info.recorded_steps))
            lost[name] = {"acked": len(steps), "recorded": len(info.recorded_steps), "missing": missing}
    return {"stats": stats, "elapsed": elapsed, "rss": rss, "lost": lost}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cube3 bench soak", description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="seconds of load (default 60)")
    p.add_argument("--sessions", type=int, default=8, help="unary Render/GetDataset workers (default 8)")
    p.add_argument("--viewers", type=int, default=8, help="steering StreamFrames viewers (default 8)")
    p.add_argument("--scanners", type=int, default=2, help="Acquire producers (default 2)")
    p.add_argument("--step-rate", type=float, default=5.0, help="steps per second per scanner (default 5)")
    p.add_argument("--ghz-seconds", type=float, default=20.0, help="ghz run on Render, if ghz is installed (0: skip)")
    p.add_argument("--ghz-concurrency", type=int, default=8)
    p.add_argument("--address", default=None, help="soak a running server on localhost instead of starting one "
                   "(RSS needs --pid)")
    p.add_argument("--pid", type=int, default=None)
    p.add_argument("--out", default="bench/results/soak.json", help="JSON output")
    args = p.parse_args(argv)
    if args.duration <= 0 or args.duration > 24 * 3600:
        raise ValueError(f"--duration {args.duration} must be in (0, 86400]")
    if args.address and not re.match(r"^(127\.0\.0\.1|localhost|\[::1\]):\d+$", args.address):
        raise ValueError(f"--address {args.address!r}: the soak only targets localhost")
    with tempfile.TemporaryDirectory(prefix="cube3-soak-") as tmp:
        proc = None
        if args.address:
            address, pid = args.address, args.pid
        else:
            proc, address = start_server(tmp)
            pid = proc.pid
        try:
            r = asyncio.run(soak(address, pid, args))
            ghz = None
            if args.ghz_seconds > 0:
                from cube3_client import Client

                with Client(address) as c:
                    ghz = run_ghz(address, args.ghz_seconds, args.ghz_concurrency, c.session_id)
                r["rss"].append((r["elapsed"] + args.ghz_seconds, rss_mib(pid)))
            alive = proc is None or proc.poll() is None
        finally:
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()
    stats, elapsed, rss = r["stats"], r["elapsed"], r["rss"]
    rows = []
    for kind in sorted(set(stats.lat) | set(stats.errors)):
        lat = stats.lat.get(kind, [])
        errs = stats.errors.get(kind, {})
        timed = kind not in ("StreamFrames frame", "session open/close")
        rows.append({"kind": kind, "count": len(lat), "per_s": len(lat) / elapsed,
                     "p50_ms": percentile(lat, 50) if timed else None, "p99_ms": percentile(lat, 99) if timed else None,
                     "errors": sum(errs.values()), "error_codes": errs})
    mib = [m for _, m in rss]
    half = [(t, m) for t, m in rss if t >= elapsed / 2]
    slope = float(np.polyfit([t for t, _ in half], [m for _, m in half], 1)[0] * 60) if len(half) >= 3 else float("nan")
    print(f"soak: {args.duration:g} s on {address}: {args.sessions} session workers, {args.viewers} viewers, "
          f"{args.scanners} scanners at {args.step_rate:g} steps/s")
    print(f"{'kind':30s} {'count':>8s} {'per s':>8s} {'p50 ms':>8s} {'p99 ms':>8s} {'errors':>7s}")
    def f(v):
        return f"{v:8.1f}" if v is not None else f"{'-':>8s}"

    for row in rows:
        print(f"{row['kind']:30s} {row['count']:8d} {row['per_s']:8.1f} {f(row['p50_ms'])} {f(row['p99_ms'])} "
              f"{row['errors']:7d} {row['error_codes'] or ''}")
    print(f"server RSS MiB: start {mib[0]:.0f}, max {max(mib):.0f}, end {mib[-1]:.0f}; "
          f"slope over the second half {slope:+.1f} MiB/min ({len(rss)} samples)")
    lost_total = sum(len(v["missing"]) for v in r["lost"].values())
    print("nothing lost: " + ", ".join(f"{k} {v['acked']} acked / {v['recorded']} recorded" for k, v in
                                      r["lost"].items()) + ("" if lost_total == 0 else f"; LOST {lost_total} steps"))
    if ghz is None and args.ghz_seconds > 0:
        print("ghz: not installed (make ghz); skipped")
    elif ghz is not None:
        if "error" in ghz:
            print(f"ghz: failed: {ghz['error']}")
        else:
            print(f"ghz Render 64x64 png, {ghz['concurrency']} concurrent, {ghz['seconds']:g} s: {ghz['count']} calls, "
                  f"{ghz['rps']:.1f}/s, p50 {ghz['p50_ms']:.1f} ms, p99 {ghz['p99_ms']:.1f} ms, status {ghz['status']} "
                  f"({ghz['server_errors']} server errors; {ghz['cut_by_ghz_stop']} in flight cut by ghz's own stop)")
    print(f"server alive at the end: {alive}")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"args": vars(args), "elapsed_s": elapsed, "rows": rows, "rss_mib": rss,
                               "rss_slope_mib_per_min": slope, "lost": r["lost"], "ghz": ghz,
                               "server_alive": alive}, indent=2))
    print(f"wrote {out}")
    return 0 if lost_total == 0 and alive else 1


if __name__ == "__main__":
    sys.exit(main())
