"""`make demo`: a local server, a built-in dataset and a client getting frames.

This first version starts the server and checks its health; until the render service
is built, its frames are PLACEHOLDERS rendered by the embedded device, labelled as such.
"""
from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import grpc
import numpy as np


def main() -> int:
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    import cube3
    from cube3.image_io import write_image

    proc = subprocess.Popen([sys.executable, "-m", "cube3.cli", "serve", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        port = None
        for line in proc.stdout:
            print("server:", line.rstrip())
            m = re.search(r"listening on [\d.]+:(\d+)", line)
            if m:
                port = int(m.group(1))
                break
        if port is None:
            print("demo: the server did not start", file=sys.stderr)
            return 1
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            status = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(), timeout=10).status
            print("health:", health_pb2.HealthCheckResponse.ServingStatus.Name(status))
        out = Path("out")
        out.mkdir(exist_ok=True)
        n = 64
        z, y, x = np.mgrid[:n, :n, :n].astype(np.float32) / (n - 1) - 0.5
        dev = cube3.Device()
        for step in range(3):
            r = np.sqrt(x * x + y * y + z * z)
            shell = np.exp(-((r - 0.3 - 0.05 * step) ** 2) / 0.002).astype(np.float32)
            vol = dev.load_volume(shell, scalar_range=(0, 1))
            cam = cube3.Camera.framing(vol.bounds, azimuth=30 * step, elevation=20)
            t = time.perf_counter()
            img = dev.render(vol, cam, 256, 256, mode="composite",
                             transfer_function=cube3.TransferFunction(opacity=[(0, 0), (1, 0.4)]))
            path = out / f"demo_placeholder_{step:03d}.png"
            write_image(path, img)
            print(f"frame {step}: PLACEHOLDER (embedded device, not yet streamed by the server) "
                  f"{(time.perf_counter() - t) * 1e3:.0f} ms -> {path}")
        return 0
    finally:
        proc.terminate()
        proc.wait(20)


if __name__ == "__main__":
    sys.exit(main())
