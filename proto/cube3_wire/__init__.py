"""The wire package: the cube3.v1 protocol as Python sees it.

- `cube3_wire.v1`: the stubs generated from proto/cube3/v1/*.proto at build time;
- `cube3_wire.names`: the proto enums <-> the names of `cube3.vocabulary` (modes, gradients,
  encodings, dtypes, back-pressure policies), built from that one vocabulary;
- `cube3_wire.decode`: wire messages -> plain cube3 types, each check naming the proto field;
- `cube3_wire.encode`: plain cube3 types -> wire messages (what clients send);
- `cube3_wire.slab`: the Acquire slab message written and read without protobuf's copies.

Imports nothing compiled beyond protobuf and numpy: a remote client runs without cube3._core.
"""
