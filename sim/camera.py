"""The simulated camera: a D435i-like colour camera that renders the simulated world.

1920x1080 with the D435i colour intrinsics, divided by ``downscale`` for CPU runs. Optional
realism, off by default so that a frame reproduces the renderer at its pose:
``exposure_s`` with the vehicle's velocity gives motion blur (renders along the motion,
averaged); ``gain`` scales brightness (under / over exposure, clipped); ``noise_std`` adds
seeded sensor noise (Gaussian read noise plus shot noise).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from flynerf.shared.messages import Intrinsics

from .world import Scene, render

__all__ = ["CameraRealism", "SimCamera", "d435i_intrinsics"]


def d435i_intrinsics(downscale: float = 1.0) -> Intrinsics:
    """D435i colour stream at 1920x1080 (about 69 x 42 degrees), scaled down by ``downscale``."""
    full = Intrinsics(1920, 1080, fx=1380.0, fy=1380.0, cx=960.0, cy=540.0)
    return full if downscale == 1 else full.scaled(1.0 / downscale)


@dataclass(frozen=True)
class CameraRealism:
    exposure_s: float = 0.0
    blur_samples: int = 5
    gain: float = 1.0
    noise_std: float = 0.0
    seed: int = 0


class SimCamera:
    """Renders ``scene`` at a camera pose; ``capture`` returns an (H, W, 3) uint8 image."""

    def __init__(self, scene: Scene, intrinsics: Intrinsics | None = None, downscale: float = 6.0,
                 realism: CameraRealism = CameraRealism(), with_depth: bool = False):
        self.scene = scene
        self.intrinsics = intrinsics or d435i_intrinsics(downscale)
        self.realism = realism
        self.with_depth = with_depth
        self._n = 0

    def capture(self, cam2world: np.ndarray, velocity_mps=None) -> tuple[np.ndarray, np.ndarray | None, float]:
        """(rgb uint8, depth metres or None, capture time) of one frame at ``cam2world``."""
        t = time.time()
        r = self.realism
        out = render(self.scene, cam2world, self.intrinsics)
        rgb = out.rgb
        if r.exposure_s > 0 and velocity_mps is not None and np.linalg.norm(velocity_mps) > 1e-6:
            acc = np.zeros_like(rgb)
            for k in range(r.blur_samples):
                c2w = np.array(cam2world, dtype=float, copy=True)
                c2w[:3, 3] += np.asarray(velocity_mps) * r.exposure_s * (k / (r.blur_samples - 1) - 0.5)
                acc += render(self.scene, c2w, self.intrinsics).rgb
            rgb = acc / r.blur_samples
        rgb = rgb * r.gain
        if r.noise_std > 0:
            rng = np.random.default_rng((r.seed, self._n))
            rgb = rgb + rng.normal(0, 1, rgb.shape) * (r.noise_std * np.sqrt(np.clip(rgb, 0, None) + 0.05))
        self._n += 1
        img = (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
        return img, (out.depth_m if self.with_depth else None), t
