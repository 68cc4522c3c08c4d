"""gRPC servicers: thin adapters from messages to the host's plain functions."""
from __future__ import annotations

import grpc

from cube3.v1 import acquisition_pb2_grpc, render_pb2_grpc


class RenderServicer(render_pb2_grpc.RenderServiceServicer):
    """RenderService; each method still answers UNIMPLEMENTED until the host is built."""


class AcquisitionServicer(acquisition_pb2_grpc.AcquisitionServiceServicer):
    """AcquisitionService; answers UNIMPLEMENTED until the host is built."""
