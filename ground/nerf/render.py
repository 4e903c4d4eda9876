"""Rendering a trained model: batches of poses at any resolution, chunked to bound memory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from flynerf.shared.messages import Intrinsics

from .model import NerfModel
from .rays import image_rays

__all__ = ["RenderedView", "render_view", "render_views"]


@dataclass
class RenderedView:
    rgb: np.ndarray  #: (H, W, 3) float32 in [0, 1]
    depth: np.ndarray  #: (H, W) float32, expected distance along the ray (world units)
    acc: np.ndarray  #: (H, W) float32 accumulated opacity


@torch.no_grad()
def render_view(model: NerfModel, cam2world: np.ndarray, intr: Intrinsics, chunk: int = 32768) -> RenderedView:
    """Render one OpenCV camera-to-world pose (novel views: no per-image appearance)."""
    model.eval()
    o, d = image_rays(cam2world, intr)
    o, d = torch.from_numpy(o), torch.from_numpy(d)
    rgb, depth, acc = [], [], []
    fast = model.field.backend == "numba"
    for s in range(0, len(o), chunk):
        r = model.render_fast(o[s : s + chunk], d[s : s + chunk]) if fast else model(o[s : s + chunk], d[s : s + chunk])
        rgb.append(r.rgb)
        depth.append(r.depth)
        acc.append(r.acc)
    h, w = intr.height, intr.width
    return RenderedView(torch.cat(rgb).clamp(0, 1).view(h, w, 3).numpy(), torch.cat(depth).view(h, w).numpy(),
                        torch.cat(acc).view(h, w).numpy())


def render_views(model: NerfModel, cam2worlds, intrinsics) -> list[RenderedView]:
    """Render a batch of poses; ``intrinsics`` is one Intrinsics or one per pose."""
    if isinstance(intrinsics, Intrinsics):
        intrinsics = [intrinsics] * len(cam2worlds)
    if len(intrinsics) != len(cam2worlds):
        raise ValueError("need one intrinsics per pose, or one for all")
    return [render_view(model, c, k) for c, k in zip(cam2worlds, intrinsics)]
