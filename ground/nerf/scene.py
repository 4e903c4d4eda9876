"""Where a capture's scene is: the box the NeRF's grid covers, from a declared box or the cameras."""

from __future__ import annotations

import math

import numpy as np

from flynerf.shared import geometry

from .data import NerfDataset
from .model import SceneNorm

__all__ = ["scene_norm_for"]


def scene_norm_for(ds: NerfDataset, inner_share: float = 0.5) -> SceneNorm:
    """Where the scene is: the declared box, else the point the cameras look at.

    Bounded (no contraction) exactly when the dataset declares its background: then nothing
    but the object is there, and the box is what the views' field of view holds about that
    point. Otherwise the box is the region of interest and everything beyond it is contracted;
    without a declared box it holds every camera as well (as nerfstudio's and mip-NeRF 360's
    normalisations do), so that what stands near the cameras — the arches a person walks past,
    a room's walls behind them — is not squeezed into the few cells of the contracted shell
    (docs/experiments/nerf-presets.md).
    """
    contracted = ds.background is None
    c2w = ds.cam2world[ds.train_idx]
    if ds.scene_box is not None:
        lo, hi = ds.scene_box
        half = (hi - lo) / 2 + 0.05 * float((hi - lo).max())
        scale = float(half.max())
        return SceneNorm(tuple(float(x) for x in (lo + hi) / 2), scale, contracted,
                         tuple(float(x) for x in half / scale), inner_share)
    origins = c2w[:, :3, 3]
    center = geometry.nearest_point_to_lines(origins, c2w[:, :3, 2])
    dist = float(np.median(np.linalg.norm(origins - center, axis=1)))
    k = ds.intrinsics[0]
    half_fov = math.atan(0.5 * max(k.width / k.fx, k.height / k.fy))
    half = dist * math.sin(half_fov) * 1.1
    if contracted:
        half = max(half, 1.05 * float(np.abs(origins - center).max()))
    return SceneNorm(tuple(float(x) for x in center), half, contracted, inner_share=inner_share)
