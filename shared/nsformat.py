"""nerfstudio's dataset format (``transforms.json``), written the same way by everyone.

``transform_matrix`` is OpenGL camera-to-world in the world frame; intrinsics are global
when every frame shares them and per frame otherwise; ``camera_model`` is ``OPENCV`` with
``k1 k2 p1 p2`` when distortion is known, else ``PINHOLE``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from . import geometry
from .messages import Intrinsics

__all__ = ["FrameEntry", "intrinsics_fields", "transforms_body"]

WORLD_FRAME = "ENU (x east, y north, z up), metres"


@dataclass
class FrameEntry:
    file_path: str
    cam2world: np.ndarray  #: OpenCV camera-to-world 4x4
    intrinsics: Intrinsics
    extra: dict = field(default_factory=dict)  #: more per-frame keys (depth_file_path, seq, ...)


def intrinsics_fields(i: Intrinsics) -> dict:
    out = {"fl_x": i.fx, "fl_y": i.fy, "cx": i.cx, "cy": i.cy, "w": i.width, "h": i.height}
    if i.distortion is not None:
        out.update(dict(zip(("k1", "k2", "p1", "p2"), i.distortion)))
        out["camera_model"] = "OPENCV"
    else:
        out["camera_model"] = "PINHOLE"
    return out


def transforms_body(entries: list[FrameEntry], **top) -> dict:
    """The body of a ``transforms.json`` for ``entries`` (in that order); ``top`` adds keys."""
    intr = [intrinsics_fields(e.intrinsics) for e in entries]
    shared = len({json.dumps(i, sort_keys=True) for i in intr}) <= 1
    body: dict = {"camera_model": intr[0]["camera_model"] if intr else "PINHOLE"}
    if shared and intr:
        body.update(intr[0])
    frames = []
    for e, i in zip(entries, intr):
        f = {"file_path": e.file_path,
             "transform_matrix": geometry.opengl_from_opencv_c2w(e.cam2world).tolist(), **e.extra}
        if not shared:
            f.update(i)
        frames.append(f)
    body["frames"] = frames
    body["world_frame"] = WORLD_FRAME
    body.update(top)
    return body
