"""Plain cube3 types and keyword arguments -> wire messages (the inverse of cube3_wire.decode):
what clients send, and the server's replies made from its plain types (cube3_wire.types)."""
from __future__ import annotations

from typing import cast

import cube3
from cube3 import presets, vocabulary as voc
from cube3.orientation import is_identity

from .names import DTYPE_ENUM, FORMAT_ENUM, GRADIENT_ENUM, MODE_ENUM
from .types import DatasetSummary, FrameLevel, Rendered
from .v1 import render_pb2 as pb


def camera_message(cam) -> pb.Camera:
    """A cube3.Camera (or anything with its attributes) as a Camera message."""
    return pb.Camera(position=list(cam.position), focal_point=list(cam.focal_point), view_up=list(cam.view_up),
                     view_angle=cam.view_angle, parallel_projection=cam.parallel_projection,
                     parallel_scale=cam.parallel_scale)


def transfer_function_message(tf) -> pb.TransferFunction:
    if tf is None:
        return pb.TransferFunction()
    if isinstance(tf, str):
        return pb.TransferFunction(preset=tf)
    if isinstance(tf, presets.PresetRef):
        msg = pb.TransferFunction(preset=tf.name)
        if tf.range is not None:
            msg.range_lo, msg.range_hi = tf.range
        return msg
    if not isinstance(tf, cube3.TransferFunction):
        raise TypeError(f"transfer_function must be a cube3.TransferFunction or a preset name, got {tf!r}")
    if tf.table2d is not None:
        raise ValueError("transfer_function.table2d is not supported over the wire yet")
    msg = pb.TransferFunction(color=[pb.ColorPoint(x=x, r=r, g=g, b=b) for x, r, g, b in tf.color.tolist()],
                              opacity=[pb.OpacityPoint(x=x, a=a) for x, a in tf.opacity.tolist()])
    if tf.range is not None:
        msg.range_lo, msg.range_hi = tf.range
    return msg


def render_params(camera, width: int, height: int, *, mode: str = voc.DEFAULT_MODE, transfer_function=None,
                  shading=False, gradient: str = voc.DEFAULT_GRADIENT, clip_planes=(),
                  sample_distance: float | None = None, depth_cue_weight: float | None = None,
                  opaque_threshold: float | None = None, encoding: str = voc.DEFAULT_ENCODING,
                  quality: int = voc.DEFAULT_JPEG_QUALITY) -> pb.RenderParams:
    """The RenderParams for cube3.Device.render's arguments plus the frame encoding."""
    if mode not in MODE_ENUM:
        raise ValueError(f"mode = {mode!r} is not one of {', '.join(MODE_ENUM)}")
    if encoding not in FORMAT_ENUM:
        raise ValueError(f"encoding = {encoding!r} is not one of {', '.join(FORMAT_ENUM)}")
    if str(gradient) not in GRADIENT_ENUM:
        raise ValueError(f"gradient = {gradient!r} is not one of {', '.join(GRADIENT_ENUM)}")
    msg = pb.RenderParams(camera=camera_message(camera), width=width, height=height, mode=MODE_ENUM[mode],
                          transfer_function=transfer_function_message(transfer_function),
                          gradient=GRADIENT_ENUM[str(gradient)],
                          encoding=pb.Encoding(format=FORMAT_ENUM[encoding], quality=quality),
                          sample_distance=sample_distance or 0.0, depth_cue_weight=depth_cue_weight or 0.0,
                          opaque_threshold=opaque_threshold or 0.0)
    if shading:
        sh = shading if isinstance(shading, cube3.Shading) else cube3.Shading()
        msg.shading.CopyFrom(pb.Shading(enabled=True, ambient=sh.ambient, diffuse=sh.diffuse, specular=sh.specular,
                                        specular_power=sh.specular_power))
    for o, n in clip_planes or ():
        msg.clip_planes.add(origin=list(o), normal=list(n))
    return msg


def dataset_info(d: DatasetSummary) -> pb.DatasetInfo:
    lo, hi = d.scalar_range
    dtype = DTYPE_ENUM[d.dtype] if d.dtype is not None else pb.DTYPE_UNSPECIFIED
    return pb.DatasetInfo(name=d.name, dims=list(d.dims or ()), dtype=dtype,
                          spacing=list(d.spacing), origin=list(d.origin), scalar_min=lo, scalar_max=hi,
                          time_series=d.time_series, recorded_steps=d.recorded_steps, live_step=d.live_step,
                          mesh=d.mesh, n_cells=d.n_cells, n_points=d.n_points, bounds=list(d.bounds),
                          private=d.private, direction=[] if is_identity(d.direction or None) else list(d.direction),
                          patient_frame=d.patient_frame, producing=d.producing)


def frame(r: Rendered, step: int, sequence: int = 1, interactive: bool = False, generation: int = 0,
          update_id: int = 0, level: FrameLevel | None = None, update_ids=()) -> pb.Frame:
    msg = pb.Frame(sequence=sequence, time_step=step, width=r.width, height=r.height, format=FORMAT_ENUM[r.format],
                   data=r.data, render_ms=r.render_ms, encode_ms=r.encode_ms, interactive=interactive,
                   quality=r.quality, params_generation=generation, update_id=update_id, update_ids=list(update_ids))
    if level is not None:
        stage = cast(pb.FrameLevel.Stage, level.stage)
        msg.level.CopyFrom(pb.FrameLevel(stage=stage, rung=level.rung, rungs=level.rungs,
                                         image_scale=level.image_scale,
                                         sample_distance_scale=level.sample_distance_scale, quality=level.quality,
                                         supersample=level.supersample, mesh_proxy=level.mesh_proxy))
    return msg


def description(max_image_side: int, engine: str) -> pb.DescribeResponse:
    """Describe's answer: the vocabulary's modes, presets and encodings, and this server's limits."""
    return pb.DescribeResponse(
        modes=[pb.ModeInfo(mode=MODE_ENUM[m], name=m, default_preset=voc.default_preset(m)) for m in voc.MODES],
        presets=[pb.PresetInfo(name=p.name, description=p.description, mode=p.mode, shading=p.shading,
                               uses_data=p.uses_data) for p in presets.PRESETS.values()],
        encodings=[pb.EncodingInfo(format=FORMAT_ENUM[e], name=e) for e in voc.ENCODINGS],
        max_image_side=max_image_side, max_clip_planes=voc.MAX_CLIP_PLANES, engine=engine)
