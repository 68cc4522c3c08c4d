"""The Cube-3 client library: AsyncClient (asyncio) and Client (the same calls, blocking).

    async with AsyncClient("127.0.0.1:50051") as c:
        info = await c.upload_volume("head", array)
        frame = await c.render("head", camera, 512, 512, mode="mip", encoding="jpeg")
        async with c.stream("head", camera, 512, 512) as s:
            async for frame in s:            # latest wins: never a backlog
                await s.set_camera(camera.orbit(5))

    with Client("127.0.0.1:50051") as c:     # blocking, for scripts and CLIs
        frame = c.render("shell", camera, 256, 256)
        image = frame.image()                # decoded numpy array

A library only: it imports the wire package (cube3_wire) and the plain cube3 types, never
the compiled device, the server or the command line, so a remote viewer runs with numpy,
grpcio and protobuf. Modules: aio (AsyncClient, FrameStream), acquisition (Acquisition),
sync (Client and its blocking wrappers), frames (Frame), channel (options), simulate
(procedural 4D series for a simulated scanner).
"""
from __future__ import annotations

from .acquisition import Acquisition
from .aio import AsyncClient, FrameStream
from .frames import Frame
from .sync import Client, SyncAcquisition, SyncStream

__all__ = ["Acquisition", "AsyncClient", "Client", "Frame", "FrameStream", "SyncAcquisition", "SyncStream"]
