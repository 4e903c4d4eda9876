"""A camera that makes its own images: a textured, moving procedural pattern.

Used where no simulated world is at hand (link tests, the streaming demo); its images have
real high-frequency content (so JPEG sizes are realistic) and its poses follow a circle around
the origin, looking at it. ``flynerf.sim`` provides the camera that renders a real scene.
"""

from __future__ import annotations

import time

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

from .base import CapturedImage

__all__ = ["SyntheticCamera", "d435i_colour_intrinsics"]


def d435i_colour_intrinsics(width: int = 1920, height: int = 1080) -> Intrinsics:
    """A RealSense D435i colour camera (69 deg horizontal FOV at 1920x1080), scaled to ``width``."""
    full = Intrinsics(1920, 1080, fx=1380.0, fy=1380.0, cx=960.0, cy=540.0)
    if (width, height) == (1920, 1080):
        return full
    s = width / 1920
    return Intrinsics(width, height, full.fx * s, full.fy * s, (width) / 2, (height) / 2)


class SyntheticCamera:
    """``n_frames`` images at ``rate_hz`` (0 = as fast as asked) of a seeded texture."""

    def __init__(self, width: int = 640, height: int = 360, n_frames: int = 100,
                 rate_hz: float = 0.0, seed: int = 0, radius_m: float = 8.0, alt_m: float = 4.0):
        self.intrinsics = d435i_colour_intrinsics(width, height)
        self.n_frames = n_frames
        self.rate_hz = rate_hz
        self.radius_m = radius_m
        self.alt_m = alt_m
        rng = np.random.default_rng(seed)
        # a texture twice the frame size: coloured noise at several scales plus stripes
        th, tw = 2 * height, 2 * width
        yy, xx = np.mgrid[0:th, 0:tw].astype(np.float32)
        tex = np.zeros((th, tw, 3), np.float32)
        for scale in (4, 16, 64):
            small = rng.random((th // scale + 2, tw // scale + 2, 3), dtype=np.float32)
            tex += np.kron(small, np.ones((scale, scale, 1), np.float32))[:th, :tw] / 3
        tex += 0.25 * np.sin(xx[..., None] * 0.05 + np.arange(3) * 2.1) * np.cos(yy[..., None] * 0.03)
        self._texture = np.clip(tex * 200, 0, 255).astype(np.uint8)
        self._i = 0
        self._t_next = None

    def read(self) -> CapturedImage | None:
        if self._i >= self.n_frames:
            return None
        if self.rate_hz > 0:
            now = time.monotonic()
            if self._t_next is None:
                self._t_next = now
            if self._t_next > now:
                time.sleep(self._t_next - now)
            self._t_next += 1.0 / self.rate_hz
        i = self._i
        self._i += 1
        h, w = self.intrinsics.height, self.intrinsics.width
        oy, ox = (7 * i) % h, (11 * i) % w
        rgb = np.ascontiguousarray(self._texture[oy : oy + h, ox : ox + w])
        angle = 2 * np.pi * i / max(self.n_frames, 1)
        eye = [self.radius_m * np.cos(angle), self.radius_m * np.sin(angle), self.alt_m]
        return CapturedImage(
            t_capture_s=time.time(),
            intrinsics=self.intrinsics,
            rgb=rgb,
            cam2world=geometry.look_at_cam2world(eye, [0.0, 0.0, 0.0]),
        )

    def close(self) -> None:
        pass
