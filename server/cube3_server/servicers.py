"""gRPC servicers: thin adapters from messages to the host's plain methods (host.py).

Each method translates a request, calls the host, and turns the host's errors into
status codes (errors.status_of); anything unexpected is logged and answers INTERNAL.
"""
from __future__ import annotations

import asyncio
import functools
import inspect
import logging

import grpc

from cube3_wire import decode as P, encode as E
from cube3_wire.v1 import acquisition_pb2_grpc, render_pb2 as pb, render_pb2_grpc

from .auth import ANONYMOUS, CALLER
from .edge import first_message
from .errors import InvalidArgument, status_of

log = logging.getLogger("cube3.rpc")


# Longest status message: messages quote the bad value, and a quoted 300 KB string would
# exceed the client's metadata limit (the client then sees RESOURCE_EXHAUSTED "Stream removed").
MAX_DETAILS = 2000


async def _abort(context, exc: BaseException):
    st = status_of(exc)
    if st is None:
        log.exception("internal error", exc_info=exc)
        st = (grpc.StatusCode.INTERNAL, f"internal error: {type(exc).__name__}")
    code, msg = st
    if len(msg) > MAX_DETAILS:
        msg = msg[:MAX_DETAILS - 40] + f"... ({len(msg)} characters, cut)"
    await context.abort(code, msg)


def adapt(fn):
    """Map host exceptions to status codes for unary and streaming handlers alike."""
    if inspect.isasyncgenfunction(fn):
        @functools.wraps(fn)
        async def gen(self, request, context):
            CALLER.set(self.host.principals.of(context.invocation_metadata()))
            try:
                async for item in fn(self, request, context):
                    yield item
            except (grpc.aio.AbortError, GeneratorExit):
                raise
            except Exception as exc:
                await _abort(context, exc)
        return gen

    # Unary calls answer within the server's deadline (uploads excepted: they last as long as the bytes).
    bounded = not fn.__name__.startswith("Upload")

    @functools.wraps(fn)
    async def unary(self, request, context):
        CALLER.set(self.host.principals.of(context.invocation_metadata()))
        try:
            coro = fn(self, request, context)
            if bounded:
                return await asyncio.wait_for(coro, self.host.limits.unary_deadline_s)
            return await coro
        except grpc.aio.AbortError:
            raise
        except asyncio.TimeoutError:
            await context.abort(grpc.StatusCode.DEADLINE_EXCEEDED,
                                f"{fn.__name__} took longer than the server's {self.host.limits.unary_deadline_s:g} s")
        except Exception as exc:
            await _abort(context, exc)
    return unary


async def _chunks(it, rpc: str):
    """The data chunks after an upload's header."""
    async for msg in it:
        if msg.WhichOneof("part") != "chunk":
            raise InvalidArgument(f"only the first {rpc} message may be a header")
        yield msg.chunk


class RenderServicer(render_pb2_grpc.RenderServiceServicer):
    def __init__(self, host):
        self.host = host

    @adapt
    async def Describe(self, request, context):
        return E.description(self.host.limits.max_image_side, self.host.renderer.engine_name)

    @adapt
    async def OpenSession(self, request, context):
        principal = self.host.principals.of(context.invocation_metadata())
        s = self.host.open_session(request.client_name, principal or ANONYMOUS)
        lim = self.host.limits
        return pb.OpenSessionResponse(session_id=s.id, limits=pb.SessionLimits(
            max_sessions=lim.max_sessions, max_bytes=lim.max_session_bytes, idle_timeout_s=lim.idle_timeout_s,
            max_chunk_bytes=lim.max_chunk_bytes))

    @adapt
    async def CloseSession(self, request, context):
        self.host.close_session(request.session_id)
        return pb.CloseSessionResponse()

    @adapt
    async def UploadVolume(self, request_iterator, context):
        it, header = await first_message(request_iterator, "part", "header", "UploadVolume")
        ds = await self.host.upload(header.session_id, P.upload_header(header), _chunks(it, "UploadVolume"))
        return E.dataset_info(ds.info())

    @adapt
    async def UploadMesh(self, request_iterator, context):
        it, header = await first_message(request_iterator, "part", "header", "UploadMesh")
        ds = await self.host.upload_mesh(header.session_id, P.mesh_header(header), _chunks(it, "UploadMesh"))
        return E.dataset_info(ds.info())

    @adapt
    async def SortCells(self, request, context):
        cam = P.camera(request.camera, "camera")
        ids, ms = await self.host.sort_cells(request.session_id, request.dataset, cam)
        return pb.SortCellsResponse(cell_ids=ids.tolist(), sort_ms=ms)

    @adapt
    async def LoadVolume(self, request, context):
        ds = await self.host.load_path(request.session_id, request.name, request.path, request.publish)
        return E.dataset_info(ds.info())

    @adapt
    async def GetDataset(self, request, context):
        if not request.wait_s >= 0:
            raise InvalidArgument(f"wait_s = {request.wait_s} must be >= 0")
        return E.dataset_info((await self.host.get_dataset(request.session_id, request.name, request.wait_s)).info())

    @adapt
    async def ListDatasets(self, request, context):
        return pb.ListDatasetsResponse(datasets=[E.dataset_info(d.info())
                                                 for d in self.host.list_datasets(request.session_id)])

    @adapt
    async def DeleteDataset(self, request, context):
        await self.host.delete_dataset(request.session_id, request.name)
        return pb.DeleteDatasetResponse()

    @adapt
    async def PublishDataset(self, request, context):
        return E.dataset_info(self.host.publish_dataset(request.session_id, request.name).info())

    @adapt
    async def Render(self, request, context):
        view = P.view(request.params, self.host.limits.max_image_side)
        step = request.time_step if request.HasField("time_step") else None
        r, shown = await self.host.render(request.session_id, request.dataset, view, step)
        return E.frame(r, shown)

    @adapt
    async def StreamFrames(self, request_iterator, context):
        from .streaming import FrameStream

        stream = FrameStream(self.host, request_iterator)
        async for frame in stream.run():
            yield frame


class AcquisitionServicer(acquisition_pb2_grpc.AcquisitionServiceServicer):
    def __init__(self, host):
        self.host = host

    @adapt
    async def Acquire(self, request_iterator, context):
        from .acquisition import Ingest

        ingest = Ingest(self.host, request_iterator)
        async for msg in ingest.run():
            yield msg
