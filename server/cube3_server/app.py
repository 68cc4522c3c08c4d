"""Server assembly: create_server() builds a grpc.aio server; serve() runs it until a signal."""
from __future__ import annotations

import asyncio
import logging
import signal
from pathlib import Path

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from cube3_wire.v1 import acquisition_pb2, acquisition_pb2_grpc, render_pb2, render_pb2_grpc

from . import reflection
from .auth import BearerTokenInterceptor
from .config import SERVER_KEEPALIVE_OPTIONS, ServerConfig
from .health import Health
from .host import Host
from .servicers import AcquisitionServicer, RenderServicer
from .wire import DecodeErrorInterceptor

log = logging.getLogger("cube3.server")

SERVICE_NAMES = (
    render_pb2.DESCRIPTOR.services_by_name["RenderService"].full_name,
    acquisition_pb2.DESCRIPTOR.services_by_name["AcquisitionService"].full_name,
)


class Server:
    """A running server: the grpc.aio server, its health servicer and bound port."""

    def __init__(self, server: grpc.aio.Server, health_servicer: Health, port: int, host: Host):
        self.grpc = server
        self.health = health_servicer
        self.port = port
        self.host = host

    async def start(self) -> None:
        await self.host.start()
        await self.grpc.start()
        for name in ("",) + SERVICE_NAMES:
            await self._set(name, health_pb2.HealthCheckResponse.SERVING)

    async def stop(self, grace: float = 5.0, drain: float = 0.0) -> None:
        """Graceful stop: report NOT_SERVING, keep accepting for `drain` seconds so health
        checkers and load balancers notice, then give in-flight calls `grace` seconds."""
        for name in ("",) + SERVICE_NAMES:
            await self._set(name, health_pb2.HealthCheckResponse.NOT_SERVING)
        if drain > 0:
            await asyncio.sleep(drain)
        await self.grpc.stop(grace)
        await self.host.stop()

    async def _set(self, name, status):
        res = self.health.set(name, status)
        if asyncio.iscoroutine(res):
            await res


def create_server(address: str = "127.0.0.1:50051", config: ServerConfig | None = None) -> Server:
    """Build (not start) a server bound to address; port 0 picks a free port."""
    config = config or ServerConfig.default()
    lim = config.limits
    options = [
        # Receive: one data chunk plus its message fields, no more (the default is 4 MiB).
        ("grpc.max_receive_message_length", lim.max_receive_bytes),
        # Send: the largest frame (max_image_side^2 RGBA float EXR) fits.
        ("grpc.max_send_message_length", lim.max_image_side ** 2 * 16 + (1 << 20)),
        *SERVER_KEEPALIVE_OPTIONS,
    ]
    host = Host(config)
    interceptors = [BearerTokenInterceptor(host.principals)] if host.principals.required else []
    server = grpc.aio.server(options=options, interceptors=[*interceptors, DecodeErrorInterceptor()])
    render_pb2_grpc.add_RenderServiceServicer_to_server(RenderServicer(host), server)
    acquisition_pb2_grpc.add_AcquisitionServiceServicer_to_server(AcquisitionServicer(host), server)
    health_servicer = Health()
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    reflection.enable(server, SERVICE_NAMES + (health_pb2.DESCRIPTOR.services_by_name["Health"].full_name,))
    if config.tls_cert or config.tls_key:
        if not (config.tls_cert and config.tls_key):
            raise ValueError("TLS needs both --tls-cert and --tls-key")
        creds = grpc.ssl_server_credentials([(Path(config.tls_key).read_bytes(), Path(config.tls_cert).read_bytes())])
        port = server.add_secure_port(address, creds)
    else:
        port = server.add_insecure_port(address)
    if port == 0:
        raise OSError(f"cannot bind {address}")
    return Server(server, health_servicer, port, host)


async def serve(host: str = "127.0.0.1", port: int = 50051, grace: float = 5.0, drain: float = 1.0,
                config: ServerConfig | None = None, companions=()) -> None:
    """Run until SIGINT/SIGTERM, then stop gracefully. companions: async callables
    start(grpc_address) -> stop coroutine function, started once the server listens and
    stopped before it (the `cube3 serve --web` command passes the browser viewer's)."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    srv = create_server(f"{host}:{port}", config)
    await srv.start()
    local = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
    stoppers = [await start(f"{local}:{srv.port}") for start in companions]
    print(f"cube3 server listening on {host}:{srv.port}", flush=True)
    kept = "a temporary folder, deleted at shutdown" if srv.host.record_temporary else "kept after shutdown"
    print(f"cube3 server recording time series in {srv.host.record_dir.resolve()} ({kept})", flush=True)
    await stop.wait()
    for stop_companion in reversed(stoppers):
        await stop_companion()
    log.info("shutting down: NOT_SERVING, %.1f s drain, %.1f s grace", drain, grace)
    print("cube3 server shutting down", flush=True)
    await srv.stop(grace, drain)
