"""The one interface every camera source implements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Protocol

import numpy as np

from flynerf.shared.messages import Intrinsics

__all__ = ["CapturedImage", "CameraSource"]


@dataclass
class CapturedImage:
    """One image as a source delivers it.

    Either ``rgb`` (H, W, 3) uint8 or ``jpeg`` bytes is set (a replayed JPEG passes through
    untouched). ``cam2world`` is an OpenCV camera-to-world pose when the source itself knows
    one (a replayed dataset, the simulator's ground truth); live cameras leave it None and the
    agent takes the pose from its pose source at ``t_capture_s``.
    """

    t_capture_s: float
    intrinsics: Intrinsics
    rgb: np.ndarray | None = None
    jpeg: bytes | None = None
    depth_m: np.ndarray | None = None
    cam2world: np.ndarray | None = None


class CameraSource(Protocol):
    """A camera: ``read()`` blocks for the next image and returns None when the source ends."""

    intrinsics: Intrinsics

    def read(self) -> CapturedImage | None: ...

    def close(self) -> None: ...


def iterate(source: CameraSource) -> Iterator[CapturedImage]:
    """Images from ``source`` until it ends."""
    while (img := source.read()) is not None:
        yield img
