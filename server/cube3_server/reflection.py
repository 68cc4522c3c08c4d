"""Server reflection, v1 and v1alpha, serving the protos with their comments.

grpcio-reflection implements v1alpha only; v1's messages are the same fields under another
package, so one servicer answers both (the v1 service is registered with v1alpha's message
classes, which read and write the same bytes). The generated stubs' descriptors carry no
comments; the files of cube3.v1 are answered from descriptors.binpb instead (written by
scripts/gen_wire.py with --include_source_info), so `grpcurl describe` shows the units,
layouts and limits the protos state."""
from __future__ import annotations

from importlib import resources

import grpc
from google.protobuf import descriptor_pb2
from grpc_reflection.v1alpha import _async, reflection, reflection_pb2

V1_SERVICE = "grpc.reflection.v1.ServerReflection"
SERVICE_NAMES = (reflection.SERVICE_NAME, V1_SERVICE)


def commented_files() -> dict[str, bytes]:
    """File name -> serialized FileDescriptorProto with source info, for the cube3.v1 protos."""
    data = resources.files("cube3_wire.v1").joinpath("descriptors.binpb").read_bytes()
    files = descriptor_pb2.FileDescriptorSet.FromString(data).file
    return {f.name: f.SerializeToString() for f in files}


class Reflection(_async.ReflectionServicer):
    def __init__(self, service_names):
        super().__init__(tuple(service_names) + SERVICE_NAMES)
        self._commented = commented_files()

    def _with_comments(self, response: reflection_pb2.ServerReflectionResponse):
        if response.HasField("file_descriptor_response"):
            files = response.file_descriptor_response.file_descriptor_proto
            for i, raw in enumerate(files):
                name = descriptor_pb2.FileDescriptorProto.FromString(raw).name
                if name in self._commented:
                    files[i] = self._commented[name]
        return response

    def _file_by_filename(self, request, filename):
        return self._with_comments(super()._file_by_filename(request, filename))

    def _file_containing_symbol(self, request, fully_qualified_name):
        response = super()._file_containing_symbol(request, fully_qualified_name)
        if response.HasField("error_response") and "." in fully_qualified_name:
            # protobuf's pool finds services, messages, enums and fields, not a service's methods:
            # a method (cube3.v1.RenderService.Render) is in its service's file.
            parent = super()._file_containing_symbol(request, fully_qualified_name.rsplit(".", 1)[0])
            if parent.HasField("file_descriptor_response"):
                response = parent
        return self._with_comments(response)


def enable(server: grpc.aio.Server, service_names) -> None:
    servicer = Reflection(service_names)
    method = grpc.stream_stream_rpc_method_handler(
        servicer.ServerReflectionInfo,
        request_deserializer=reflection_pb2.ServerReflectionRequest.FromString,
        response_serializer=reflection_pb2.ServerReflectionResponse.SerializeToString)
    for name in SERVICE_NAMES:
        server.add_generic_rpc_handlers((grpc.method_handlers_generic_handler(name, {"ServerReflectionInfo": method}),))
