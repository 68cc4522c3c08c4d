"""`make demo`: a local server, its built-in dataset, a simulated scanner and a viewer receiving frames.

1. `cube3 serve --port 0` in a subprocess, recording where `cube3 serve` does by default
   ($XDG_DATA_HOME/cube3/recordings), under a name of its own per run (heart-<time>);
2. one frame of the built-in dataset 'shell' through Render;
3. `cube3 scan --simulate heart` in a subprocess, feeding 40 steps of 96^3 uint16 at 10 steps/s;
4. a viewer (the client library's StreamFrames) that waits for the series, orbits the camera,
   prints every frame's step, size and timings, and the frames/s; frames go to out/demo/.
Everything stops by itself after the scanner's last step (at most DEMO_SECONDS).
"""
from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

DEMO_SECONDS = 40.0


def start_server() -> tuple[subprocess.Popen, int, str]:
    """`cube3 serve --port 0`: (the process, its port, the folder it records in), once it has said."""
    proc = subprocess.Popen([sys.executable, "-m", "cube3_app.cli", "serve", "--port", "0", "--drain", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None, "stdout is a pipe"
    port = None
    for line in proc.stdout:
        print("server:", line.rstrip(), flush=True)
        m = re.search(r"listening on [\d.]+:(\d+)", line)
        port = int(m.group(1)) if m else port
        m = re.search(r"recording time series in (.+) \(", line)
        if port is not None and m:
            return proc, port, m.group(1)
    raise RuntimeError("the server did not start")


def main() -> int:
    import cube3
    from cube3_client import Client

    out = Path("out/demo")
    out.mkdir(parents=True, exist_ok=True)
    series = time.strftime("heart-%Y%m%d-%H%M%S")  # a new recorded series per run, kept
    server, port, recordings = start_server()
    address = f"127.0.0.1:{port}"
    scanner = None
    try:
        with Client(address) as c:
            c.wait_ready(20)
            cam = cube3.Camera.framing((0, 63, 0, 63, 0, 63), azimuth=30, elevation=20)
            f = c.render("shell", cam, 256, 256, transfer_function="ramp")
            f.save(out / "shell.png")
            print(f"built-in dataset 'shell': one frame by Render, {f.width}x{f.height}, "
                  f"render {f.render_ms:.1f} ms -> {out / 'shell.png'}", flush=True)
            scanner = subprocess.Popen([sys.executable, "-m", "cube3_app.cli", "scan", "--server", address,
                                        "--dataset", series, "--simulate", "heart", "--dims", "96",
                                        "--steps", "40", "--rate", "10", "--slabs", "4", "--quiet"])
            info = c.get_dataset(series, wait=20)
            print(f"viewer: dataset {series!r} appeared ({'x'.join(map(str, info.dims))}), streaming", flush=True)
            nx, ny, nz = info.dims
            cam = cube3.Camera.framing((0, nx - 1, 0, ny - 1, 0, nz - 1), azimuth=30, elevation=20)
            frames, t_end = [], time.monotonic() + DEMO_SECONDS
            with c.stream(series, cam, 384, 384, encoding="jpeg", quality=85, transfer_function="hot",
                          interaction={"still_ms": 100}) as s:
                while time.monotonic() < t_end:
                    f = s.next(max(1.0, t_end - time.monotonic()))
                    frames.append(f)
                    span = f.received - frames[0].received
                    fps = (len(frames) - 1) / span if span > 0 else 0.0
                    new_step = len(frames) == 1 or f.time_step != frames[-2].time_step
                    if new_step or not f.interactive or f.sequence % 20 == 0:
                        print(f"viewer: frame {f.sequence:4d} shows step {f.time_step:3d}  "
                              f"{f.width}x{f.height} {'interactive' if f.interactive else 'full       '}  "
                              f"render {f.render_ms:5.1f} ms  encode {f.encode_ms:4.1f} ms  "
                              f"{fps:5.1f} frames/s", flush=True)
                    if new_step:
                        f.save(out / f"heart_step{f.time_step:03d}.png")
                    if scanner.poll() is None:
                        cam = cam.orbit(azimuth=4)  # steer while the scanner runs
                        s.set_camera(cam)
                    elif not f.interactive and f.time_step == c.get_dataset(series).live_step:
                        break  # the scanner is done and the last step is shown at full quality
            steps = sorted({f.time_step for f in frames})
            span = frames[-1].received - frames[0].received
            print(f"viewer: {len(frames)} frames in {span:.1f} s ({(len(frames) - 1) / max(span, 1e-9):.1f} "
                  f"frames/s), steps {steps[0]}..{steps[-1]} ({len(steps)} distinct); frames in {out}/",
                  flush=True)
            rc = scanner.wait(30)
            info = c.get_dataset(series)
            print(f"recording: {len(info.recorded_steps)} steps on disk (OME-Zarr) in {recordings}/{series}.ome.zarr, "
                  f"kept; scanner exit {rc}", flush=True)
        return 0 if rc == 0 else 1
    finally:
        if scanner is not None and scanner.poll() is None:
            scanner.kill()
            scanner.wait()
        server.terminate()
        server.wait(20)


if __name__ == "__main__":
    sys.exit(main())
