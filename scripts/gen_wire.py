"""Generate the Python stubs of proto/cube3/v1/*.proto into the wire package (cube3_wire/v1).

protoc names a generated module after its .proto path (cube3/v1/render.proto ->
cube3.v1.render_pb2, and acquisition_pb2 imports `from cube3.v1 import render_pb2`); the
stubs live in the wire package instead, so those imports are rewritten to cube3_wire.v1.
The descriptors (file names, the package cube3.v1 on the wire) are unchanged.

    python scripts/gen_wire.py PROTO_ROOT OUT_DIR     # writes OUT_DIR/cube3_wire/v1/*.py[i]

It also writes OUT_DIR/cube3_wire/v1/descriptors.binpb, the protos as a FileDescriptorSet with
their comments (source info), which the server's reflection serves: the generated stubs drop
the comments, and `grpcurl describe` shows what the descriptors carry.
"""
from __future__ import annotations

import pathlib
import re
import sys
import tempfile


def main(proto_root: str, out_dir: str) -> int:
    from grpc_tools import protoc

    root = pathlib.Path(proto_root).resolve()
    protos = sorted(str(p) for p in (root / "cube3" / "v1").glob("*.proto"))
    dest = pathlib.Path(out_dir) / "cube3_wire" / "v1"
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        rc = protoc.main(["protoc", f"-I{root}", f"--python_out={tmp}", f"--pyi_out={tmp}",
                          f"--grpc_python_out={tmp}", *protos])
        if rc == 0:
            rc = protoc.main(["protoc", f"-I{root}", "--include_source_info",
                              f"--descriptor_set_out={dest / 'descriptors.binpb'}", *protos])
        if rc != 0:
            print(f"gen_wire: protoc failed ({rc})", file=sys.stderr)
            return rc
        for src in sorted((pathlib.Path(tmp) / "cube3" / "v1").iterdir()):
            text = re.sub(r"\bfrom cube3\.v1 import\b", "from cube3_wire.v1 import", src.read_text())
            target = dest / src.name
            if not target.exists() or target.read_text() != text:
                target.write_text(text)
    init = dest / "__init__.py"
    if not init.exists():
        init.write_text('"""Generated from proto/cube3/v1 at build time (scripts/gen_wire.py); never edited."""\n')
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
