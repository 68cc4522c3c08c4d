"""`cube3 upload` (a file to a server's datasets) and `cube3 datasets` (list, delete)."""
from __future__ import annotations

import argparse

from .remote import check_connection_args, connection_args, reach

UPLOAD_EXAMPLE = """examples:
  cube3 upload head.nii.gz --server 127.0.0.1:50051 --dataset head --publish
  cube3 upload part.vtu --server 127.0.0.1:50051 --dataset part --publish --scalars temperature
"""


def register(sub) -> None:
    u = sub.add_parser("upload", help="upload a volume or mesh file to a server",
                       description="Upload one volume (any format cube3 render reads) or mesh (.vtu, .vtk) to a "
                                   "server. Without --publish the dataset is private to this command's session and "
                                   "freed when it ends.",
                       epilog=UPLOAD_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    connection_args(u)
    u.add_argument("file", help="the volume or mesh file")
    u.add_argument("--dataset", required=True, help="dataset name on the server")
    u.add_argument("--publish", action="store_true",
                   help="visible to every session and kept after this command (else private, and gone at exit)")
    u.add_argument("--scalars", default=None, help="meshes: the point array to render (default: the first)")
    u.set_defaults(run=run_upload)

    d = sub.add_parser("datasets", help="list a server's datasets, or delete some",
                       description="List the datasets this client can see on a server (private ones are another "
                                   "session's and never listed), or delete datasets this session made.")
    connection_args(d)
    d.add_argument("--delete", nargs="+", metavar="NAME", default=None, help="delete these datasets")
    d.set_defaults(run=run_datasets)


def run_upload(args) -> int:
    from cube3.io import MeshFile, load

    check_connection_args(args)
    source = load(args.file)
    if not isinstance(source, MeshFile):
        if args.scalars:
            raise ValueError("--scalars is for meshes; a volume has one scalar per voxel")
        if source.n_steps > 1:
            raise ValueError(f"{args.file}: a series of {source.n_steps} steps; send it with "
                             f"cube3 scan --file {args.file} --dataset {args.dataset}")
    with reach(args) as c:
        if isinstance(source, MeshFile):
            info = c.upload_mesh(args.dataset, args.file, scalars=args.scalars, publish=args.publish)
            what = f"mesh of {info.n_cells} cells"
        else:
            info = c.upload_volume(args.dataset, source.data, spacing=source.spacing, origin=source.origin,
                                   publish=args.publish, direction=source.direction,
                                   patient_frame=source.patient_frame)
            what = f"{'x'.join(map(str, info.dims))} volume"
    kept = "published: every session sees it" if args.publish else \
        "private: it was freed when this command ended (use --publish to keep it)"
    print(f"cube3 upload: {args.dataset} ({what}) on {args.server}; {kept}")
    return 0


def describe(d) -> str:
    if d.mesh:
        kind = f"mesh, {d.n_cells} cells"
    else:
        kind = ("series, " if d.time_series else "volume, ") + "x".join(map(str, d.dims))
        if d.time_series:
            kind += f", {len(d.recorded_steps)} steps"
    return f"{d.name:24s} {kind}{'  (private)' if d.private else ''}"


def run_datasets(args) -> int:
    check_connection_args(args)
    with reach(args) as c:
        if args.delete:
            for name in args.delete:
                c.delete_dataset(name)
                print(f"cube3 datasets: deleted {name}")
            return 0
        for d in c.list_datasets():
            print(describe(d))
    return 0
