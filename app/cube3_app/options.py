"""Options every `cube3` command and the browser viewer share, parsed one way: --size
(WIDTHxHEIGHT), the camera (the data's framing, --camera overrides, --azimuth/--elevation/
--zoom/--parallel) and the kinds of output file."""
from __future__ import annotations

import json
import os

from cube3.camera import VIEWS, default_view
from cube3.vocabulary import DEFAULT_IMAGE_SIZE

DEFAULT_SIZE = "{}x{}".format(*DEFAULT_IMAGE_SIZE)
DEFAULT_SERVER = "127.0.0.1:50051"
SERVER_HELP = f"HOST:PORT (default $CUBE3_SERVER, else {DEFAULT_SERVER})"


def default_server() -> str:
    """The address commands talk to and `cube3 serve` listens on: $CUBE3_SERVER or 127.0.0.1:50051."""
    return os.environ.get("CUBE3_SERVER") or DEFAULT_SERVER


def split_address(text: str, option: str = "--server") -> tuple[str, int]:
    """HOST:PORT, the port in 0..65535 (checked before connecting)."""
    host, sep, port = text.rpartition(":")
    if not (sep and host and port.isdigit() and int(port) <= 65535):
        raise ValueError(f"{option} {text!r} must be HOST:PORT, e.g. {DEFAULT_SERVER}")
    return host, int(port)


def parse_size(text: str, limit: int | None = None, where: str = "an image") -> tuple[int, int]:
    """--size WIDTHxHEIGHT, each side in 1..limit (the device's MAX_IMAGE_SIDE by default)."""
    from cube3.vocabulary import MAX_IMAGE_SIDE

    limit = MAX_IMAGE_SIDE if limit is None else limit
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size {text!r} must be WIDTHxHEIGHT, e.g. 512x512") from None
    if not (0 < w <= limit and 0 < h <= limit):
        raise ValueError(f"--size {text!r}: each side of {where} must be in 1..{limit}")
    return w, h


CAMERA_KEYS = ("position", "focal_point", "view_up", "view_angle", "parallel_projection", "parallel_scale")


def parse_camera(spec: str) -> dict:
    """'position=0,0,5 focal_point=0,0,0 view_up=0,1,0 view_angle=30', JSON, or a .json file."""
    text = spec.strip()
    if text.lower().endswith(".json") and os.path.isfile(text):
        with open(text, encoding="utf-8") as f:
            text = f.read()
    if text.startswith("{"):
        try:
            values = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--camera: not valid JSON ({exc})") from None
    else:
        values = {}
        for item in text.replace(";", " ").split():
            if "=" not in item:
                raise ValueError(f"--camera item {item!r} must be key=value (keys: {', '.join(CAMERA_KEYS)})")
            key, val = item.split("=", 1)
            nums = [v for v in val.split(",") if v]
            try:
                values[key] = [float(v) for v in nums] if len(nums) > 1 else (
                    val.lower() in ("1", "true", "yes", "on") if key == "parallel_projection" else float(nums[0]))
            except (ValueError, IndexError):
                raise ValueError(f"--camera {key}={val!r} is not a number or a list of numbers") from None
    bad = [k for k in values if k not in CAMERA_KEYS]
    if bad:
        raise ValueError(f"--camera: unknown key {bad[0]!r} (keys: {', '.join(CAMERA_KEYS)})")
    return values


def orbit_camera(bounds, azimuth=0.0, elevation=0.0, zoom=1.0, parallel=False, overrides: dict | None = None,
                 view: str | None = None, roll: float = 0.0):
    """The data's framing from an anatomical view (vtkRenderer.ResetCamera), VTK-style overrides
    applied, then vtkCamera.Azimuth, Elevation, Roll and Zoom, in that order."""
    from dataclasses import asdict

    from cube3.camera import Camera

    if not zoom > 0:
        raise ValueError(f"--zoom {zoom} must be positive")
    cam = Camera.framing(bounds, view=view, parallel=parallel)
    if overrides:
        cam = Camera(**{**asdict(cam), **overrides})
    if azimuth or elevation:
        cam = cam.orbit(azimuth, elevation)
    return cam.rolled(roll).zoomed(zoom)


def check_mpi(ranks: int) -> None:
    """--mpi N: N >= 0, and what N ranks need is installed, checked before mpirun starts them
    (else each rank printed its own ImportError traceback)."""
    import shutil

    if ranks < 0:
        raise ValueError(f"--mpi {ranks} must be a positive number of ranks (0: no MPI)")
    if ranks == 0:
        return
    if shutil.which("mpirun") is None:
        raise ValueError(f"--mpi {ranks} needs OpenMPI's mpirun (Debian: apt-get install openmpi-bin "
                         "libopenmpi-dev)")
    try:
        import mpi4py  # noqa: F401  (the package only: MPI itself starts in the ranks)
    except ImportError:
        raise ValueError(f"--mpi {ranks} needs mpi4py: install the mpi extra: pip install 'cube3[mpi]'") from None


def scalar_range(args) -> tuple[float, float] | None:
    """--range LO HI, or --window W --level L (the radiologists' words for the same thing:
    LO = L - W/2, HI = L + W/2), checked (None when neither is given)."""
    window, level = getattr(args, "window", None), getattr(args, "level", None)
    if (window is None) != (level is None):
        raise ValueError("--window and --level go together (the range is LEVEL - WINDOW/2 .. LEVEL + WINDOW/2)")
    if window is not None:
        if args.range:
            raise ValueError("--range and --window/--level say the same thing; give one of them")
        if not window > 0:
            raise ValueError(f"--window {window:g} must be positive")
        return (float(level - window / 2), float(level + window / 2))
    if not args.range:
        return None
    lo, hi = args.range
    if not hi > lo:
        raise ValueError(f"--range {lo:g} {hi:g} must be increasing")
    return (float(lo), float(hi))


def add_range_args(group) -> None:
    """--range LO HI and its alias --window W --level L (render, render --server, view)."""
    group.add_argument("--range", nargs=2, type=float, metavar=("LO", "HI"),
                       help="the data range the preset maps (default: the preset's own, e.g. percentiles)")
    group.add_argument("--window", type=float, metavar="W", help="window width, with --level: --range L-W/2 L+W/2")
    group.add_argument("--level", type=float, metavar="L", help="window centre, with --window")


def add_camera_args(group, azimuth: float = 0.0, elevation: float = 0.0) -> None:
    """The camera options, one meaning in every command (render, render --server, view)."""
    group.add_argument("--azimuth", type=float, default=azimuth,
                       help=f"degrees about the view-up axis, as vtkCamera.Azimuth (default {azimuth:g})")
    group.add_argument("--elevation", type=float, default=elevation,
                       help=f"degrees about the right axis, as vtkCamera.Elevation (default {elevation:g})")
    group.add_argument("--roll", type=float, default=0.0,
                       help="degrees about the view direction, as vtkCamera.Roll (default 0)")
    group.add_argument("--zoom", type=float, default=1.0,
                       help="> 1 sees closer, as vtkCamera.Zoom: a narrower view angle (default 1)")
    group.add_argument("--view", choices=tuple(VIEWS), default=None,
                       help="start from this anatomical view (RAS world: superior up for the four side views, "
                            "anterior up from above or below); default: anterior for data in a patient frame, "
                            "else looking down -z with +y up as VTK's reset camera")
    group.add_argument("--parallel", action="store_true", help="parallel projection")
    group.add_argument("--camera", metavar="SPEC",
                       help="VTK camera values overriding the framing: 'position=x,y,z focal_point=x,y,z "
                            "view_up=x,y,z view_angle=30 parallel_scale=S' or JSON, or a .json file")


def make_camera(bounds, args, patient_frame: str | None = None):
    """The framing from --view (or the data's default view), --camera overrides, then
    --azimuth/--elevation/--roll/--zoom."""
    view = args.view or default_view(patient_frame)
    return orbit_camera(bounds, args.azimuth, args.elevation, args.zoom, args.parallel,
                        parse_camera(args.camera) if args.camera else None, view=view, roll=args.roll)


def check_output(path: str, n_frames: int) -> str:
    from cube3.image_io import is_movie, is_sequence_pattern

    ext = os.path.splitext(path)[1].lower()
    if is_movie(path):
        return "movie"
    if ext not in (".png", ".exr", ".tif", ".tiff", ".jpg", ".jpeg"):
        raise ValueError(f"-o {path}: unknown output type {ext or '(none)'}; use .png .exr .tif .jpg, "
                         "a pattern like f_%04d.png, or .mp4 .gif")
    if is_sequence_pattern(path):
        return "sequence"
    if n_frames > 1:
        raise ValueError(f"-o {path}: {n_frames} frames need a movie (.mp4, .gif) or a numbered pattern "
                         "(f_%04d.png)")
    return "image"
