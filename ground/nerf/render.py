"""Rendering a trained model: batches of poses at any resolution, chunked to bound memory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from flynerf.shared.messages import Intrinsics

from .model import NerfModel
from .rays import contrast_edges, image_rays, subpixel_rays

__all__ = ["RenderedView", "render_view", "render_views"]


@dataclass
class RenderedView:
    rgb: np.ndarray  #: (H, W, 3) float32 in [0, 1]
    depth: np.ndarray  #: (H, W) float32, expected distance along the ray (world units)
    acc: np.ndarray  #: (H, W) float32 accumulated opacity


@torch.no_grad()
def render_view(model: NerfModel, cam2world: np.ndarray, intr: Intrinsics, chunk: int | None = None) -> RenderedView:
    """Render one OpenCV camera-to-world pose (novel views: no per-image appearance), on the
    model's device, ``chunk`` rays at a time (default 32768 on a CPU, 131072 on a GPU);
    the result is in host memory."""
    model.eval()
    dev = model.device
    chunk = chunk or (32768 if dev.type == "cpu" else 131072)
    o, d = image_rays(cam2world, intr)
    rgb, depth, acc = _render_rays(model, o, d, chunk)
    h, w = intr.height, intr.width
    if model.cfg.antialias:  # the high-contrast pixels again, as the mean of several rays (see ModelConfig.antialias)
        edge = np.flatnonzero(contrast_edges(rgb.clamp(0, 1).view(h, w, 3).cpu().numpy(), model.cfg.antialias_contrast))
        if len(edge):
            k = model.cfg.antialias_rays
            so, sd = subpixel_rays(cam2world, intr, edge, k)
            s_rgb, s_depth, s_acc = _render_rays(model, so, sd, chunk)
            e = torch.from_numpy(edge).to(dev)
            rgb[e] = (rgb[e] + s_rgb.view(-1, k, 3).sum(1)) / (k + 1)
            depth[e] = (depth[e] + s_depth.view(-1, k).sum(1)) / (k + 1)
            acc[e] = (acc[e] + s_acc.view(-1, k).sum(1)) / (k + 1)
    return RenderedView(rgb.clamp(0, 1).view(h, w, 3).cpu().numpy(), depth.view(h, w).cpu().numpy(),
                        acc.view(h, w).cpu().numpy())


def _render_rays(model: NerfModel, o: np.ndarray, d: np.ndarray, chunk: int):
    dev = model.device
    o, d = torch.from_numpy(np.ascontiguousarray(o)).to(dev), torch.from_numpy(np.ascontiguousarray(d)).to(dev)
    rgb, depth, acc = [], [], []
    fast = model.field.backend == "numba"
    for s in range(0, len(o), chunk):
        r = model.render_fast(o[s : s + chunk], d[s : s + chunk]) if fast else model(o[s : s + chunk], d[s : s + chunk])
        rgb.append(r.rgb.float())
        depth.append(r.depth.float())
        acc.append(r.acc.float())
    return torch.cat(rgb), torch.cat(depth), torch.cat(acc)


def render_views(model: NerfModel, cam2worlds, intrinsics) -> list[RenderedView]:
    """Render a batch of poses; ``intrinsics`` is one Intrinsics or one per pose."""
    if isinstance(intrinsics, Intrinsics):
        intrinsics = [intrinsics] * len(cam2worlds)
    if len(intrinsics) != len(cam2worlds):
        raise ValueError("need one intrinsics per pose, or one for all")
    return [render_view(model, c, k) for c, k in zip(cam2worlds, intrinsics)]
