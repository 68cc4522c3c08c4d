"""grpc.health.v1.Health with Check, Watch and List (grpcio-health-checking leaves List
unimplemented: it answered UNIMPLEMENTED with Python exception text)."""
from __future__ import annotations

from grpc_health.v1 import health, health_pb2


class Health(health.aio.HealthServicer):
    async def List(self, request, context) -> health_pb2.HealthListResponse:
        """Every service with a status: "" (the whole server) and each service by name."""
        return health_pb2.HealthListResponse(statuses={
            name: health_pb2.HealthCheckResponse(status=status) for name, status in self._server_status.items()})
