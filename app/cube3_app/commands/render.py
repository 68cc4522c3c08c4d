"""`cube3 render FILE -o out.png`: pictures of a file on the embedded device (no server).

One image, a numbered sequence, or a movie of an orbit or of a 4D playback. Exit codes: those
of every subcommand (cube3_app.exits).
"""
from __future__ import annotations

import argparse
import os

from ..exits import OK, TABLE, CannotWrite
from ..options import (
    DEFAULT_SIZE,
    add_camera_args,
    add_range_args,
    check_mpi,
    check_output,
    make_camera,
    parse_size,
    scalar_range,
)
from ..progress import progress

DEFAULT_FPS = 24.0

EXAMPLE = """examples:
  cube3 render head.nii.gz -o out.png --preset mr-brain --azimuth 30 --elevation 10 --mode composite
  cube3 render frog_tissues.vti -o frog.png --preset labels --colorbar --elevation 60
  cube3 render ct_folder/ -o bone.png --preset ct-bone          # a DICOM series folder
  cube3 render scan.raw --dims 256x256x128 --dtype uint16 --spacing 0.5,0.5,1 -o scan.png
  cube3 render 'slices/z_%04d.tif' -o stack.exr --preset mip-grey   # numbered TIFF/PNG/EXR slices
  cube3 render head.vti -o orbit.mp4 --orbit 72 --fps 24        # a 360-degree orbit movie
  cube3 render beating.nii.gz -o beat.gif --time all            # 4D playback (also a folder of steps)
  cube3 render head.vti -o 'frames/f_####.png' --orbit 36       # a numbered image sequence
  cube3 render head.vti -o v.png --camera "position=0,-400,0 focal_point=0,0,0 view_up=0,0,1"
  cube3 render scan.raw --dims 512x512x512 --dtype uint16 -o scan.png --mpi 4   # 4 MPI ranks

inputs: .vti .vtk .vtr .nrrd .nhdr .mha .mhd .nii .nii.gz, DICOM folders, multi-page TIFF,
  numbered PNG/TIFF/EXR slices, raw (--dims/--dtype), folders of steps (4D).
outputs: .png .tif .exr .jpg, patterns with %04d or ####, .mp4 .gif.

""" + TABLE


def register(sub) -> None:
    from cube3.presets import PRESETS
    from cube3.vocabulary import DEFAULT_ENGINE, ENGINES, MODES

    p = sub.add_parser("render", help="render a volume file to an image or movie (embedded device)",
                       description="Render a volume file to an image, a numbered sequence or a movie with "
                                   "the embedded device. The camera frames the data's bounds (ParaView's "
                                   "reset camera), then orbits by --azimuth/--elevation.",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="volume file, folder (DICOM series, slices, 4D steps) or pattern")
    p.add_argument("-o", "--output", required=True, help="image (.png .exr .tif .jpg), pattern (f_%%04d.png) "
                                                         "or movie (.mp4 .gif)")
    look = p.add_argument_group("look")
    look.add_argument("--preset", choices=sorted(PRESETS), default=None,
                      help="transfer function preset (default: labels for label volumes, mip-grey for "
                           "--mode mip/minip/xray, else mr-brain); "
                      + "; ".join(f"{k}: {v.description}" for k, v in PRESETS.items()))
    look.add_argument("--mode", default=None, choices=MODES, help="VCU operation (default: the preset's)")
    look.add_argument("--shading", dest="shading", action="store_true", default=None, help="Phong shading on")
    look.add_argument("--no-shading", dest="shading", action="store_false", help="shading off")
    add_range_args(look)
    look.add_argument("--label-colors", metavar="FILE", help="label colours: lines 'value r g b [a]' or JSON")
    look.add_argument("--colorbar", action="store_true", help="draw a colour bar at the right")
    look.add_argument("--annotate", action="store_true",
                      help="draw the file name, the time step and a scale bar (in the data's units) on each frame")
    look.add_argument("--background", metavar="COLOUR",
                      help="composite over a colour (black, white, slate, #rrggbb, r,g,b); default: "
                           "transparent (PNG/TIFF alpha, EXR premultiplied)")
    look.add_argument("--engine", default=DEFAULT_ENGINE, choices=ENGINES, help="embedded device engine")
    look.add_argument("--size", default=DEFAULT_SIZE, help=f"WIDTHxHEIGHT (default {DEFAULT_SIZE})")
    add_camera_args(p.add_argument_group("camera"))
    data = p.add_argument_group("data")
    data.add_argument("--dims", help="raw files: NXxNYxNZ")
    data.add_argument("--dtype", help="raw files: uint8 int8 uint16 int16 uint32 int32 float32 float64")
    data.add_argument("--endian", choices=["little", "big"], default="little", help="raw files (default little)")
    data.add_argument("--offset", type=int, default=0, help="raw files: header bytes to skip")
    data.add_argument("--spacing", help="SX,SY,SZ (raw files and slices; overrides the file's)")
    data.add_argument("--origin", help="OX,OY,OZ (overrides the file's)")
    data.add_argument("--scalars", help="point array to render (VTK files with several)")
    remote = p.add_argument_group("server (cube3_client): INPUT is then a dataset name on the server")
    remote.add_argument("--server", metavar="HOST:PORT", help="render one frame on a cube3 server")
    remote.add_argument("--token", help="bearer token for --server (or set CUBE3_TOKEN)")
    data.add_argument("--time", default="0", help="time step of a 4D dataset, or 'all' for a playback")
    p.add_argument("--mpi", type=int, default=0, metavar="N",
                   help="render on N local MPI ranks (sort-last, cube3.parallel); the same picture")
    anim = p.add_argument_group("animation")
    anim.add_argument("--orbit", type=int, default=0, metavar="N", help="N frames of a 360-degree orbit")
    anim.add_argument("--fps", type=float, default=None,
                      help=f"movie frame rate (default: a --time all playback's own, one frame per time step of "
                           f"the series, as a 4D NIfTI's header gives it (pixdim[4], the TR); else {DEFAULT_FPS:g}, "
                           "as for orbits and folders of steps, which carry no time)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and summary")
    p.set_defaults(run=run)


def movie_fps(args, time_step_s: float | None = None) -> float:
    """--fps, else one frame per time step of the series (time_step_s seconds), else 24."""
    if args.fps is not None:
        if not args.fps > 0:
            raise ValueError(f"--fps {args.fps:g} must be positive")
        return args.fps
    return 1.0 / time_step_s if time_step_s else DEFAULT_FPS


def raw_layout(args):
    from cube3 import io

    if not (args.dims or args.dtype):
        return None
    if not (args.dims and args.dtype):
        raise ValueError("raw files need both --dims NXxNYxNZ and --dtype")
    return io.RawLayout(io.parse_dims(args.dims), args.dtype, args.endian, args.offset)


def load_input(args):
    from cube3 import io

    check_mpi(args.mpi)
    raw = raw_layout(args)
    spacing = io.parse_vec3("--spacing", args.spacing) if args.spacing else None
    origin = io.parse_vec3("--origin", args.origin) if args.origin else None
    return io.load(args.input, raw=raw, spacing=spacing, origin=origin, scalars=args.scalars)


def choose_look(vf, data, args):
    """(transfer function, mode, shading, label values or None, label colours or None)."""
    from cube3 import presets

    preset = presets.get(args.preset) if args.preset else presets.default_for(data, vf.labels, args.mode)
    colours = presets.read_label_colours(args.label_colors) if args.label_colors else None
    labels = None
    if preset.name == "labels":
        from cube3.io import label_values

        labels = label_values(data)
        if labels is None:
            raise ValueError(f"{vf.path}: --preset labels needs a label volume (integer values, "
                             "at most 256 distinct); this one is not")
        tf = presets.label_transfer_function(labels, colours, spacing=vf.spacing)
        mode, shading = preset.mode, preset.shading
    else:
        tf, mode, shading = preset.apply(data)
    tf = presets.with_range(tf, scalar_range(args))
    mode = args.mode or mode
    shading = shading if args.shading is None else args.shading
    return tf, mode, shading, labels, colours, preset.name


def plan_frames(vf, args):
    """[(time step, azimuth offset)] for the output: one frame, an orbit, or a playback."""
    if args.time == "all":
        steps = list(range(vf.n_steps))
    else:
        try:
            t = int(args.time)
        except ValueError:
            raise ValueError(f"--time {args.time!r} must be a step number or 'all'") from None
        if not 0 <= t < vf.n_steps:
            raise ValueError(f"--time {t}: {vf.path} has {vf.n_steps} time step(s), 0..{vf.n_steps - 1}")
        steps = [t]
    if args.orbit < 0:
        raise ValueError(f"--orbit {args.orbit} must be >= 0")
    n = max(args.orbit, 1)
    if len(steps) > 1 and args.orbit:
        return [(steps[k % len(steps)], 360.0 * k / n) for k in range(max(n, len(steps)))]
    if args.orbit:
        return [(steps[0], 360.0 * k / n) for k in range(n)]
    return [(t, 0.0) for t in steps]


def run(args) -> int:
    """Errors go to cube3_app.exits (one exit code per kind); OSError here is the output's."""
    from cube3 import io

    if args.server:
        from .remote import render_remote

        return render_remote(args)
    width, height = parse_size(args.size)
    vf = load_input(args)
    try:
        if isinstance(vf, io.MeshFile):
            return render_mesh(vf, args, width, height)
        frames_plan = plan_frames(vf, args)
        kind = check_output(args.output, len(frames_plan))
        return render_volume(vf, args, width, height, frames_plan, kind)
    except OSError as exc:
        raise CannotWrite(f"{args.output}: {exc}") from None


def render_volume(vf, args, width, height, frames_plan, kind) -> int:
    import time

    from cube3 import Device
    from cube3.annotate import annotate
    from cube3.image_io import MovieWriter, over_background, parse_color, sequence_path, write_image
    from cube3.presets import colorbar

    background = parse_color(args.background) if args.background else None
    data0 = vf.step(frames_plan[0][0])
    tf, mode, shading, labels, colours, preset_name = choose_look(vf, data0, args)
    dev = Device(engine=args.engine)
    vol = dev.load_volume(data0, spacing=vf.spacing, origin=vf.origin, direction=vf.direction)
    base = make_camera(vf.bounds, args, vf.patient_frame)
    shown_step = frames_plan[0][0]
    playback = args.time == "all" and not args.orbit
    movie = MovieWriter(args.output, fps=movie_fps(args, vf.time_step_s if playback else None)) \
        if kind == "movie" else None
    t0 = time.perf_counter()
    written = []
    closed = False
    try:
        with progress(args.quiet, len(frames_plan), f"rendering {len(frames_plan)} frames") as bar:
            for k, (step, az) in enumerate(frames_plan):
                if step != shown_step:
                    vol.write(vf.step(step))
                    vol.commit()
                    shown_step = step
                cam = base.orbit(az, 0.0) if az else base
                if args.mpi:
                    from cube3.parallel.launch import render_file_mpi

                    img = render_file_mpi(args.mpi, vf, step, vol, cam, width, height, mode=mode,
                                          transfer_function=tf, shading=shading, raw=raw_layout(args))
                else:
                    img = dev.render(vol, cam, width, height, mode=mode, transfer_function=tf, shading=shading)
                if background is not None:
                    img = over_background(img, background)
                if args.colorbar:
                    img = colorbar(img, tf, vol.scalar_range, label_values=labels, colours=colours)
                if args.annotate:
                    img = annotate(img, annotation_lines(vf, step), cam, vf.units)
                try:
                    if movie is not None:
                        movie.append(img)
                    else:
                        path = sequence_path(args.output, k) if kind == "sequence" else args.output
                        if kind == "sequence":
                            os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
                        write_image(path, img)
                        written.append(path)
                except (ValueError, OSError) as exc:
                    raise CannotWrite(str(exc)) from None
                bar.advance(1)
        if movie is not None:
            closed = True
            try:
                movie.close()
            except (ValueError, OSError) as exc:
                raise CannotWrite(str(exc)) from None
    finally:
        if movie is not None and not closed:
            movie.__exit__(RuntimeError, None, None)  # stop ffmpeg, keep the error
    if not args.quiet:
        dt = time.perf_counter() - t0
        what = f"{len(frames_plan)} frames" if len(frames_plan) > 1 else "1 frame"
        steps = f", {vf.n_steps} time steps" if vf.n_steps > 1 else ""
        print(f"wrote {args.output if kind != 'sequence' else written[0] + ' ...'} ({what}, {width}x{height}, "
              f"{mode}, preset {preset_name}, "
              f"engine {args.engine}, {vf.format} {vf.shape[2]}x{vf.shape[1]}x{vf.shape[0]}{steps}, "
              f"{dt:.2f} s)")
    return OK


def annotation_lines(vf, step: int) -> list[str]:
    """--annotate's text: the file, and for a series the step (and its time when the file says)."""
    lines = [os.path.basename(os.path.normpath(vf.path))]
    if vf.n_steps > 1:
        when = f", t = {step * vf.time_step_s:g} s" if vf.time_step_s else ""
        lines.append(f"step {step} of {vf.n_steps}{when}")
    return lines


def render_mesh(mf, args, width: int, height: int) -> int:
    """Unstructured grids go to the mesh renderer (cube3.mesh: sort + projected tetrahedra): one
    picture, or an orbit (--orbit N: a movie or a numbered sequence, each frame sorted for its
    camera), with the preset (resolved against the mesh's point scalars), --range, --background,
    --colorbar and the camera options; what meshes cannot do is refused, saying why."""
    import time

    import numpy as np

    from cube3 import Device, presets
    from cube3.annotate import annotate
    from cube3.image_io import MovieWriter, over_background, parse_color, sequence_path, write_image

    for name, why in (("mpi", "--mpi: the MPI render group renders volumes, not meshes"),
                      ("label_colors", "--label-colors: a mesh has no label volume")):
        if getattr(args, name):
            raise ValueError(why)
    if str(args.time) == "all":
        raise ValueError("--time all: a mesh file holds one time step")
    if args.mode not in (None, "composite"):
        raise ValueError(f"--mode {args.mode}: meshes are drawn by projected tetrahedra, which composite only")
    if args.shading:
        raise ValueError("--shading: projected tetrahedra carry no gradients to shade with")
    if args.engine != "fast":
        raise ValueError("--engine sim: the sim engine renders volumes; meshes have one renderer")
    if args.orbit < 0:
        raise ValueError(f"--orbit {args.orbit} must be >= 0")
    n_frames = max(args.orbit, 1)
    kind = check_output(args.output, n_frames)
    background = parse_color(args.background) if args.background else None
    t0 = time.perf_counter()
    dev = Device(engine="fast")
    mesh = dev.load_mesh(mf.grid, scalars=args.scalars)
    cam = make_camera(mesh.bounds, args)
    b = mesh.bounds
    diag = float(np.linalg.norm([b[1] - b[0], b[3] - b[2], b[5] - b[4]])) or 1.0
    ref = presets.PresetRef(args.preset) if args.preset else presets.PresetRef("", default=True).for_mesh()
    tf = ref.resolve(mesh.scalars, extent=diag)
    if tf.table2d is not None:
        raise ValueError(f"--preset {args.preset}: its 2D table needs gradients, which meshes do not have")
    preset_name = ref.name
    tf = presets.with_range(tf, scalar_range(args))
    movie = MovieWriter(args.output, fps=movie_fps(args)) if kind == "movie" else None
    with progress(args.quiet or n_frames == 1, n_frames, f"rendering {n_frames} frames") as bar:
        for k in range(n_frames):
            view = cam.orbit(360.0 * k / n_frames, 0.0) if k else cam
            img = dev.render_mesh(mesh, view, width, height, transfer_function=tf)
            if background is not None:
                img = over_background(img, background)
            if args.colorbar:
                img = presets.colorbar(img, tf, mesh.scalar_range)
            if args.annotate:
                img = annotate(img, [os.path.basename(os.path.normpath(mf.path))], view)
            if movie is not None:
                movie.append(img)
            else:
                path = sequence_path(args.output, k) if kind == "sequence" else args.output
                os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
                write_image(path, img)
            bar.advance(1)
    if movie is not None:
        movie.close()
    if not args.quiet:
        what = f"{n_frames} frames, " if n_frames > 1 else ""
        print(f"wrote {args.output} ({what}{width}x{height}, mesh of {mesh.n_cells} cells, scalars "
              f"{mesh.scalars_name!r}, preset {preset_name}, {time.perf_counter() - t0:.2f} s)")
    return 0
