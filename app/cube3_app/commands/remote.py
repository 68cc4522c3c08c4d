"""`cube3 scan` (simulated acquisition device) and `cube3 view` (frame viewer)."""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time
from typing import TYPE_CHECKING

from ..exits import INCOMPLETE, OK, NoAnswer

if TYPE_CHECKING:
    from cube3_client import Frame

SCAN_EXAMPLE = """examples:
  cube3 scan --server 127.0.0.1:50051 --dataset live --simulate heart --dims 128 --steps 20 --rate 5
  cube3 scan --server 127.0.0.1:50051 --dataset flow --simulate blobs --slabs 8 --rate 0   # as fast as possible
  cube3 scan --server 127.0.0.1:50051 --dataset ct4d --file series.nii.gz --slabs 8
  cube3 scan --server 127.0.0.1:50051 --dataset steps --file steps_folder/      # a folder of VTK images
"""
VIEW_EXAMPLE = """examples:
  cube3 view --server 127.0.0.1:50051 --dataset live --frames 30 --output frames/
  cube3 view --server 127.0.0.1:50051 --dataset live --frames 120 --orbit 120 --encoding jpeg
  cube3 view --server 127.0.0.1:50051 --dataset live --replay --output replay/ --format exr
"""


CONNECT_TIMEOUT = 3.0


def connection_args(p) -> None:
    from ..options import SERVER_HELP, default_server

    p.add_argument("--server", default=default_server(), help=SERVER_HELP)
    p.add_argument("--token", default=None, help="bearer token (or set CUBE3_TOKEN)")
    p.add_argument("--tls-ca", default=None, help="PEM root certificate: connect with TLS")
    p.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT,
                   help=f"seconds to wait for the server to answer (default {CONNECT_TIMEOUT:g})")


def check_connection_args(args) -> None:
    """--server and --connect-timeout, checked before connecting."""
    from ..options import split_address

    split_address(args.server)
    timeout = getattr(args, "connect_timeout", CONNECT_TIMEOUT)
    if not timeout > 0:
        raise ValueError(f"--connect-timeout {timeout:g} must be > 0")


def register(sub) -> None:
    from cube3 import vocabulary as voc
    from cube3.presets import PRESETS

    from ..options import DEFAULT_SIZE, add_camera_args

    p = sub.add_parser("scan", help="simulated acquisition device feeding time steps",
                       description="Stream time steps of a 4D dataset to a server, like a scanner; shows a "
                                   "progress bar of the recorded steps, then the achieved volumes/s and MB/s and "
                                   "where the server records the series.",
                       epilog=SCAN_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    connection_args(p)
    p.add_argument("--dataset", required=True, help="dataset name on the server")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--simulate", choices=["heart", "blobs", "crack"], help="procedural time series")
    src.add_argument("--file", help="4D file to replay (4D NIfTI, a folder of VTK images, ...)")
    p.add_argument("--dims", default="128", metavar="N",
                   help="voxels of a simulated series: N (a cube) or NxNxN, as --dims elsewhere (default 128)")
    p.add_argument("--steps", type=int, default=None, help="steps to send (default 20; files: all their steps)")
    p.add_argument("--rate", type=float, default=5.0, help="steps per second (0: as fast as the server takes them)")
    p.add_argument("--slabs", type=int, default=1, help="send each step as K slabs of cross-sections")
    p.add_argument("--policy", choices=voc.BACK_PRESSURE, default=voc.DEFAULT_BACK_PRESSURE,
                   help="back-pressure when viewers fall behind (default drop_oldest)")
    p.add_argument("--retry-for", type=float, default=60.0, metavar="S",
                   help="when the server goes away, reconnect for up to S seconds and resend the steps it has not "
                        "recorded (default 60; 0: give up at once)")
    p.add_argument("--append", action="store_true",
                   help="add steps to an existing series (without it, an existing series is refused)")
    p.add_argument("--quiet", action="store_true", help="no progress bar (the summary stays)")
    p.set_defaults(run=run_scan)

    v = sub.add_parser("view", help="stream frames from a server and save them",
                       description="Stream frames of a dataset from a server; print fps and latency; save "
                                   "PNG or EXR sequences. Waits for the dataset to appear.",
                       epilog=VIEW_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    connection_args(v)
    v.add_argument("--dataset", required=True)
    v.add_argument("--frames", type=int, default=30,
                   help="frames to receive (default 30); fewer when the dataset has no more to show: a static "
                        "dataset's one picture (without --orbit), a series' last step once its producer finished")
    v.add_argument("--output", default=None, help="folder for the frames (frame_000001.png, ...)")
    v.add_argument("--format", choices=["png", "exr"], default="png", help="files written to --output")
    v.add_argument("--encoding", choices=voc.ENCODINGS, default=None,
                   help="wire encoding (default: png, or exr_half for --format exr)")
    v.add_argument("--size", default=DEFAULT_SIZE, help=f"WIDTHxHEIGHT (default {DEFAULT_SIZE})")
    v.add_argument("--mode", default=voc.DEFAULT_MODE, choices=voc.MODES, help="VCU operation (default composite)")
    v.add_argument("--preset", default=None, choices=sorted(PRESETS),
                   help="transfer function preset, resolved by the server against the dataset (default: "
                        "mip-grey for --mode mip/minip/xray, else mr-brain, as cube3 render)")
    v.add_argument("--orbit", type=int, default=0, metavar="N",
                   help="turn the camera through a 360-degree orbit in N frames, as cube3 render --orbit N")
    v.add_argument("--target-fps", type=float, default=None, metavar="N",
                   help="let the server reduce frames while the view changes to hold N frames/s (with --orbit), "
                        "and print fps, latency and bytes per level at the end (default: every frame full size)")
    add_camera_args(v.add_argument_group("camera"), azimuth=30.0, elevation=20.0)
    v.add_argument("--replay", action="store_true", help="play the recorded steps from the first")
    v.add_argument("--wait", type=float, default=60.0, help="seconds to wait for the dataset (default 60)")
    v.add_argument("--timeout", type=float, default=120.0,
                   help="seconds to wait for the next frame before giving up (exit 7; default 120)")
    v.set_defaults(run=run_view)


def connect(args):
    from cube3_client import Client

    ca_path = getattr(args, "tls_ca", None)
    ca = pathlib.Path(ca_path).read_bytes() if ca_path else None
    token = getattr(args, "token", None) or os.environ.get("CUBE3_TOKEN") or None
    return Client(args.server, token=token, root_certificates=ca)


def reach(args):
    """A client of --server that answered within --connect-timeout, or CannotConnect."""
    from ..exits import CannotConnect

    timeout = getattr(args, "connect_timeout", CONNECT_TIMEOUT)
    client = connect(args)
    try:
        client.wait_ready(timeout)
    except TimeoutError:
        client.close()
        raise CannotConnect(f"cannot connect to {args.server} — is `cube3 serve` running? (no answer within "
                            f"--connect-timeout {timeout:g} s)") from None
    return client


def scan_source(args):
    """(shape, dtype, scalar_range, geometry, n_steps, step(i) -> volume); geometry: the
    Acquire keywords spacing, origin, direction and patient_frame (a file's own)."""
    import numpy as np

    if args.simulate:
        from cube3.io import parse_dims
        from cube3_client.simulate import VMAX, series

        nx, ny, nz = parse_dims(args.dims)
        if not nx == ny == nz:
            raise ValueError(f"--dims {args.dims!r}: a simulated series is a cube, N or NxNxN")
        n = nx
        gen = series(args.simulate, n)
        return (n, n, n), np.uint16, (0.0, float(VMAX)), {}, args.steps or 20, gen
    from cube3.io import MeshFile, load

    vf = load(args.file)
    if isinstance(vf, MeshFile):
        raise ValueError(f"--file {args.file}: is a mesh, not a volume series")
    first = vf.data
    lo, hi = float(first.min()), float(first.max())
    n = args.steps or vf.n_steps  # more steps than the file has cycle through it
    geometry = dict(spacing=vf.spacing, origin=vf.origin, direction=vf.direction, patient_frame=vf.patient_frame)
    return vf.shape, first.dtype, (lo, hi if hi > lo else lo + 1), geometry, n, (lambda t: vf.step(t % vf.n_steps))


def check_scan_args(args) -> None:
    check_connection_args(args)
    for name in ("steps", "slabs"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise ValueError(f"--{name} {getattr(args, name)} must be >= 1")
    if not args.rate >= 0:
        raise ValueError(f"--rate {args.rate} must be >= 0")
    if not args.retry_for >= 0:
        raise ValueError(f"--retry-for {args.retry_for} must be >= 0")


def recording_note(ready) -> str:
    """Where the server records the series, as AcquireReady says."""
    if not ready.recording:
        return ""
    kept = "a temporary folder, deleted when the server stops" if ready.recording_temporary else "kept"
    return f"; on the server in {ready.recording} ({kept})"


def run_scan(args) -> int:
    check_scan_args(args)
    shape, dtype, rng, geometry, n_steps, gen = scan_source(args)
    import numpy as np

    from cube3.process import keep_freed_memory
    from cube3_client.producer import Producer

    from ..progress import progress

    keep_freed_memory()  # before the client's threads start: no page faults per message (cube3.process)
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize

    def retrying(text: str) -> None:
        print(f"cube3 scan: {text}", file=sys.stderr, flush=True)

    with progress(args.quiet, n_steps, "steps recorded") as bar, \
            Producer(lambda: reach(args), args.dataset, shape, dtype, retry_for=args.retry_for, slabs=args.slabs,
                     append=args.append, on_ack=lambda ack: bar.advance(1), on_retry=retrying,
                     connect_timeout=args.connect_timeout, scalar_range=rng, back_pressure=args.policy,
                     **geometry) as producer:
        first = producer.first
        print(f"cube3 scan: {args.dataset} {shape[2]}x{shape[1]}x{shape[0]} {np.dtype(dtype).name}, "
              f"{n_steps} steps from step {first}, {args.slabs} slab(s) each, "
              f"rate {args.rate or 'max'}/s", flush=True)
        t0 = time.perf_counter()
        for i in range(n_steps):
            if args.rate > 0:
                delay = t0 + i / args.rate - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            producer.send(first + i, gen(i))
        acked = len(producer.finish())
        dt = time.perf_counter() - t0
    again = ""
    if producer.reconnects:
        again = (f" ({producer.reconnects} reconnect(s); {len(producer.recorded_unacked)} step(s) recorded as the "
                 "server went away, their acks lost)")
    print(f"cube3 scan: {producer.recorded} of {n_steps} steps recorded ({acked} acknowledged) in {dt:.2f} s: "
          f"{n_steps / dt:.2f} volumes/s, {n_steps * nbytes / dt / 1e6:.1f} MB/s{again}"
          f"{recording_note(producer.ready)}", flush=True)
    return OK if producer.recorded == n_steps else INCOMPLETE


def check_view_args(args) -> tuple[int, int]:
    """Every argument of `cube3 view`, before connecting; returns (width, height)."""
    from cube3 import vocabulary as voc

    from ..options import parse_camera, parse_size

    check_connection_args(args)
    size = parse_size(args.size, limit=voc.MAX_WIRE_IMAGE_SIDE, where="a server's frame")
    if args.frames < 1:
        raise ValueError(f"--frames {args.frames} must be >= 1")
    if args.orbit < 0:
        raise ValueError(f"--orbit {args.orbit} must be >= 0")
    if not args.wait >= 0:
        raise ValueError(f"--wait {args.wait:g} must be >= 0")
    if not args.timeout > 0:
        raise ValueError(f"--timeout {args.timeout:g} must be > 0")
    if not args.zoom > 0:
        raise ValueError(f"--zoom {args.zoom:g} must be positive")
    if args.camera:
        parse_camera(args.camera)
    return size


def next_frame(s, args, series_ended) -> Frame | None:
    """The stream's next frame, or None once series_ended() (asked about every second while
    waiting); NoAnswer when none came within --timeout."""
    deadline = time.monotonic() + args.timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise NoAnswer(f"no frame within --timeout {args.timeout:g} s from {args.server} (dataset "
                           f"{args.dataset!r}: a series whose producer stopped, or a server too busy?)")
        try:
            return s.next(min(left, 1.0))
        except TimeoutError:
            if series_ended():
                return None


def run_view(args) -> int:
    """Frames of a dataset until --frames, or until it has no more to show: a static dataset's
    picture (or its orbit's frames), a replay's last recorded step, a live series' every step
    (a step the live stream skipped is asked for by seeking to it) until its producer finishes."""
    import numpy as np

    from cube3 import presets, vocabulary as voc
    from cube3_wire.decode import dataset_bounds

    from ..exits import CannotWrite
    from ..options import make_camera

    width, height = check_view_args(args)
    preset_name = args.preset or voc.default_preset(args.mode)
    preset = presets.get(preset_name)
    encoding = args.encoding or ("exr_half" if args.format == "exr" else "png")
    if args.output:
        try:
            os.makedirs(args.output, exist_ok=True)
        except OSError as exc:
            raise CannotWrite(f"--output {args.output}: {exc}") from None
    with reach(args) as c:
        print(f"cube3 view: waiting up to {args.wait:g} s for dataset {args.dataset!r} on {args.server}", flush=True)
        # A series that appears while the viewer waits is shown from its first step, one that
        # exists already from the live step on.
        watched_from_start = not exists(c, args.dataset)
        info = c.get_dataset(args.dataset, wait=args.wait)
        cam = make_camera(dataset_bounds(info), args, info.patient_frame)
        stats: list[Frame] = []
        shown: set[int] = set()  # the steps of a live series shown so far
        pending: dict[int, float] = {}  # generation -> time the camera was sent
        latencies = []
        # Every frame at the size asked for (the frames are saved): no reduced steering frames.
        full_size = {"scale": 1.0, "sample_distance_scale": 1.0}
        last_step = info.recorded_steps[-1] if info.recorded_steps else None
        live_series = info.time_series and not (args.orbit or args.replay)
        ended = None
        following = True  # the stream follows the live step (else it shows a step sought)

        def unseen() -> tuple[list[int], bool]:
            """The recorded steps from the first one shown on that are not shown yet, in order,
            and whether a producer is still adding steps."""
            now = c.get_dataset(args.dataset)
            first = min(now.recorded_steps, default=None) if watched_from_start else min(shown, default=None)
            return [k for k in now.recorded_steps if first is not None and k >= first and k not in shown], \
                now.producing

        def series_ended() -> bool:
            missing, producing = unseen()
            return live_series and bool(shown) and not missing and not producing

        sent: dict[int, float] = {}  # update_id -> perf_counter when sent (--target-fps report)
        with c.stream(args.dataset, cam, width, height, mode=args.mode,
                      transfer_function=presets.PresetRef(preset_name), shading=preset.shading,
                      encoding=encoding, wait=args.wait, target_fps=args.target_fps or 0,
                      interaction=full_size if args.target_fps is None else {}) as s:
            if args.replay:
                s.play(0, steps_per_second=10)
            while len(stats) < args.frames:
                f = next_frame(s, args, series_ended)
                if f is None:
                    ended = f"the series ended (its producer finished) at step {max(shown)}"
                    break
                if live_series and f.time_step in shown:
                    continue  # following live again after a seek: a step already shown
                if live_series and (shown or watched_from_start):
                    missing = [k for k in unseen()[0] if k < f.time_step]
                    if missing:  # the live stream skipped steps: show them first, in order
                        s.seek(missing[0])
                        following = False
                        continue
                stats.append(f)
                shown.add(f.time_step)
                if f.params_generation in pending:
                    latencies.append((f.received - pending.pop(f.params_generation)) * 1e3)
                    pending = {g: t for g, t in pending.items() if g > f.params_generation}
                kind = "interactive" if f.interactive else "full"
                print(f"frame {f.sequence:5d}  step {f.time_step:5d}  {f.width}x{f.height} {f.format} {kind:11s} "
                      f"render {f.render_ms:6.1f} ms  encode {f.encode_ms:5.1f} ms", flush=True)
                if args.output:
                    save(f, os.path.join(args.output, f"frame_{f.sequence:06d}.{args.format}"))
                if args.orbit:
                    cam = cam.orbit(azimuth=360.0 / args.orbit)
                    gen = s.set_camera(cam)
                    pending[gen] = sent[gen] = time.perf_counter()
                elif not info.time_series:
                    ended = "a static dataset has one picture per camera (--orbit N turns the camera for more)"
                    break
                elif args.replay and f.time_step == last_step:
                    ended = f"the replay reached the last recorded step, {last_step}"
                    break
                elif live_series:
                    following = show_next_step(s, unseen()[0], following)
        if len(stats) > 1:
            span = stats[-1].received - stats[0].received
            fps = (len(stats) - 1) / span if span > 0 else float("inf")
            steps = sorted({f.time_step for f in stats})
            msg = f"cube3 view: {len(stats)} frames, {fps:.1f} frames/s, steps {steps[0]}..{steps[-1]} " \
                  f"({len(steps)} distinct)"
            if latencies:
                lat = np.array(latencies)
                msg += (f", camera->frame latency p50 {np.percentile(lat, 50):.1f} ms"
                        f" p95 {np.percentile(lat, 95):.1f} ms")
            print(msg, flush=True)
            if args.target_fps is not None:
                from cube3_client.stats import by_level, format_levels

                print(f"cube3 view: per level (target {args.target_fps:g} frames/s)\n"
                      f"{format_levels(by_level(stats, sent))}", flush=True)
    if ended:
        print(f"cube3 view: {len(stats)} of {args.frames} frames: {ended}", file=sys.stderr)
    return OK


def exists(c, name: str) -> bool:
    import grpc

    try:
        c.get_dataset(name)
    except grpc.RpcError as exc:
        if exc.code() != grpc.StatusCode.NOT_FOUND:
            raise
        return False
    return True


def save(f: Frame, path: str) -> None:
    from ..exits import CannotWrite

    try:
        f.save(path)
    except OSError as exc:
        raise CannotWrite(f"{path}: {exc}") from None


def show_next_step(s, missing: list[int], following: bool) -> bool:
    """After a frame of a live series: seek to the first recorded step not shown yet (the live
    stream shows only the latest), or follow the live step again when none is missing.
    Returns whether the stream now follows the live step."""
    if missing:
        s.seek(missing[0])
        return False
    if not following:
        s.follow_live()
    return True


# Options of `cube3 render` that need the file or the embedded device: with --server they are
# refused, each with the reason, instead of being ignored.
REMOTE_REFUSED = {
    "mpi": "--mpi renders a file on local MPI ranks; a server has its own render group (cube3 serve --mpi N)",
    "label_colors": "--label-colors: label colours do not travel over the wire; the server's labels preset uses "
                    "its palette",
    "colorbar": "--colorbar needs the transfer function the server resolves from its data, which the frame "
                "does not carry",
    "orbit": "--orbit with --server: stream the orbit with `cube3 view --orbit` instead",
    "dims": "--dims/--dtype describe a raw file; with --server INPUT is a dataset name",
    "spacing": "--spacing/--origin change a file's geometry; with --server INPUT is a dataset on the server",
    "origin": "--spacing/--origin change a file's geometry; with --server INPUT is a dataset on the server",
    "scalars": "--scalars picks an array of a file; with --server INPUT is a dataset on the server",
}


def check_remote_options(args) -> None:
    for name, why in REMOTE_REFUSED.items():
        if getattr(args, name, None):
            raise ValueError(why)
    if args.engine != "fast":
        raise ValueError("--engine picks the embedded device's engine; a server renders with its own")
    if str(args.time) == "all":
        raise ValueError("--time all with --server: stream the steps with `cube3 view --replay` instead")


def render_remote(args) -> int:
    """`cube3 render --server HOST:PORT DATASET -o out.png`: one frame of a server's dataset,
    drawn as `cube3 render FILE` draws the file: the same preset (resolved by the server against
    its data), mode, shading, camera (--camera, --azimuth/--elevation/--zoom/--parallel),
    --range, --time, --background and -q. The frame comes as premultiplied RGBA8 (EXR float for
    .exr outputs), so the written file is what the embedded device would have written."""
    import time

    import numpy as np

    from cube3 import presets, vocabulary as voc
    from cube3.image_io import over_background, parse_color, write_image
    from cube3_wire.decode import dataset_bounds

    from ..exits import CannotWrite
    from ..options import check_output, make_camera, parse_camera, parse_size, scalar_range

    check_remote_options(args)
    check_connection_args(args)
    width, height = parse_size(args.size, limit=voc.MAX_WIRE_IMAGE_SIDE, where="a server's frame")
    if not args.zoom > 0:
        raise ValueError(f"--zoom {args.zoom:g} must be positive")
    if args.camera:
        parse_camera(args.camera)
    check_output(args.output, 1)
    background = parse_color(args.background) if args.background else None
    preset_name = args.preset or voc.default_preset(args.mode or "")
    preset = presets.get(preset_name)
    mode = args.mode or preset.mode
    shading = preset.shading if args.shading is None else args.shading
    tf = presets.PresetRef(preset_name, scalar_range(args))
    try:
        step = None if str(args.time) in ("", "0", "live") else int(args.time)
    except ValueError:
        raise ValueError(f"--time {args.time!r} must be a step number") from None
    exr = os.path.splitext(args.output)[1].lower() == ".exr"
    t0 = time.perf_counter()
    with reach(args) as c:
        info = c.get_dataset(args.input)
        bounds = dataset_bounds(info)
        cam = make_camera(bounds, args, info.patient_frame)
        f = c.render(args.input, cam, width, height, mode=mode, transfer_function=tf, shading=shading,
                     time_step=step, encoding="exr_float" if exr else "rgba8")
    img = f.image()
    img = img.astype(np.float32) if exr else img.astype(np.float32) / 255.0
    if background is not None:
        img = over_background(img, background)
    try:
        write_image(args.output, img)
    except OSError as exc:
        raise CannotWrite(f"{args.output}: {exc}") from None
    if not args.quiet:
        print(f"wrote {args.output} (1 frame, {width}x{height}, {mode}, preset {preset_name}, step {f.time_step}, "
              f"from {args.server}: render {f.render_ms:.1f} ms, encode {f.encode_ms:.1f} ms, "
              f"{time.perf_counter() - t0:.2f} s)")
    return 0
