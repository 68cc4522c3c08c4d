"""`cube3 render FILE -o out.png`: one picture of a file, on the embedded device."""
from __future__ import annotations

import argparse

EXAMPLE = """examples:
  cube3 render head.vti -o head.png
  cube3 render head.vti -o head.png --mode mip --azimuth 30 --elevation 10 --size 800x600
"""


def register(sub) -> None:
    p = sub.add_parser("render", help="render a volume file to an image (embedded device)",
                       description="Render a volume file to an image with the embedded device.",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="volume file (.vti, .vtk, .nrrd, .mha, ...)")
    p.add_argument("-o", "--output", required=True, help="output image (.png, .exr, .tif)")
    p.add_argument("--mode", default="composite",
                   choices=["composite", "mip", "minip", "xray", "depth_cue", "first_opaque"])
    p.add_argument("--engine", default="fast", choices=["fast", "sim"])
    p.add_argument("--size", default="512x512", help="WIDTHxHEIGHT (default 512x512)")
    p.add_argument("--azimuth", type=float, default=0.0, help="degrees about the view-up axis")
    p.add_argument("--elevation", type=float, default=0.0, help="degrees about the right axis")
    p.add_argument("--shading", action="store_true", help="Phong gradient shading")
    p.set_defaults(run=run)


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size {text!r} must be WIDTHxHEIGHT, e.g. 512x512") from None
    return w, h


def run(args) -> int:
    from .. import Camera, Device, TransferFunction
    from ..image_io import write_image

    width, height = parse_size(args.size)
    dev = Device(engine=args.engine)
    vol = dev.load_volume(args.input)
    cam = Camera.framing(vol.bounds, azimuth=args.azimuth, elevation=args.elevation)
    tf = (TransferFunction.grey_ramp() if args.mode in ("mip", "minip")
          else TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (1, 0.2)]))
    img = dev.render(vol, cam, width, height, mode=args.mode, transfer_function=tf, shading=args.shading)
    write_image(args.output, img)
    print(f"wrote {args.output} ({width}x{height}, {args.mode}, engine {args.engine})")
    return 0
