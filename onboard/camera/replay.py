"""A camera that replays a folder of images with poses: any nerfstudio ``transforms.json``.

Global or per-frame intrinsics are honoured; poses come from ``transform_matrix`` (OpenGL
camera-to-world) and are handed on as OpenCV camera-to-world. JPEG files pass through
byte-for-byte; other formats (PNG) are decoded and handed on as pixels.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

from .base import CapturedImage

__all__ = ["ReplayCamera"]

_INTR_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h")


def _intrinsics(d: dict, fallback: dict, where: str) -> Intrinsics:
    merged = {**fallback, **{k: d[k] for k in d if k in _INTR_KEYS + ("k1", "k2", "p1", "p2")}}
    missing = [k for k in _INTR_KEYS if k not in merged]
    if missing:
        raise ValueError(f"{where}: intrinsics {missing} are missing")
    dist = None
    if any(k in merged for k in ("k1", "k2", "p1", "p2")):
        dist = tuple(float(merged.get(k, 0.0)) for k in ("k1", "k2", "p1", "p2"))
    return Intrinsics(int(merged["w"]), int(merged["h"]), float(merged["fl_x"]), float(merged["fl_y"]),
                      float(merged["cx"]), float(merged["cy"]), dist)


class ReplayCamera:
    """Images of a nerfstudio-format dataset in file order, at ``rate_hz`` (0 = unpaced)."""

    def __init__(self, dataset: str | Path, rate_hz: float = 0.0, loop: bool = False):
        self.root = Path(dataset)
        path = self.root / "transforms.json" if self.root.is_dir() else self.root
        if not path.is_file():
            raise FileNotFoundError(f"no transforms.json at {path}")
        self.root = path.parent
        meta = json.loads(path.read_text())
        frames = meta.get("frames")
        if not isinstance(frames, list) or not frames:
            raise ValueError(f"{path}: 'frames' must be a non-empty list")
        self._global = {k: meta[k] for k in meta if k in _INTR_KEYS + ("k1", "k2", "p1", "p2")}
        self._frames = frames
        self._path = path
        self.intrinsics = _intrinsics(frames[0], self._global, f"{path} frame 0")
        self.rate_hz = rate_hz
        self.loop = loop
        self._i = 0

    def __len__(self) -> int:
        return len(self._frames)

    def read(self) -> CapturedImage | None:
        if self._i >= len(self._frames):
            if not self.loop:
                return None
            self._i = 0
        if self.rate_hz > 0 and self._i:
            time.sleep(1.0 / self.rate_hz)
        f = self._frames[self._i]
        where = f"{self._path} frame {self._i}"
        self._i += 1
        c2w_gl = np.asarray(f.get("transform_matrix"), dtype=float)
        if c2w_gl.shape == (3, 4):
            c2w_gl = np.vstack([c2w_gl, [0, 0, 0, 1]])
        if c2w_gl.shape != (4, 4):
            raise ValueError(f"{where}: transform_matrix must be 4x4")
        img_path = self.root / f["file_path"]
        if not img_path.is_file() and img_path.suffix == "":
            img_path = img_path.with_suffix(".png")  # Blender datasets leave the suffix off
        intr = _intrinsics(f, self._global, where)
        data = img_path.read_bytes()
        cap = CapturedImage(time.time(), intr, cam2world=geometry.opencv_from_opengl_c2w(c2w_gl))
        if data[:2] == b"\xff\xd8":
            cap.jpeg = data
        else:
            from PIL import Image

            with Image.open(img_path) as im:
                cap.rgb = np.asarray(im.convert("RGB"))
        return cap

    def close(self) -> None:
        pass
