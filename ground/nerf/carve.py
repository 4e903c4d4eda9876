"""Space carving from a declared background: what the training views see *through* is empty.

Only for datasets that declare their background colour (Blender's white). A pixel counts as
background when it and its 8 neighbours all have that colour; a grid vertex is carved when at
least ``min_views`` training views see background where it projects. This uses colours, not the
alpha channel. The occupancy grid then never samples carved cells — the single biggest win for
object scenes (and it costs a few seconds once).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["carve_vertices", "carved_cells"]


def _bg_masks(images: np.ndarray, background: np.ndarray, tol: float = 2.5 / 255) -> torch.Tensor:
    m = torch.from_numpy(np.all(np.abs(images - background) <= tol, axis=-1))
    # erode: background only where the whole 3x3 neighbourhood is
    inv = (~m).float()[:, None]
    return F.max_pool2d(inv, 3, stride=1, padding=1)[:, 0] < 0.5


@torch.no_grad()
def carve_vertices(images: np.ndarray, cam2world: np.ndarray, intrinsics, background: np.ndarray,
                   world_points: torch.Tensor, min_views: int = 2) -> torch.Tensor:
    """Boolean (V,) — True where ``world_points`` (V, 3) are seen as background."""
    masks = _bg_masks(images, background)
    count = torch.zeros(len(world_points), dtype=torch.int16, device=world_points.device)
    p = world_points.float()
    for i in range(len(images)):
        w2c = torch.from_numpy(np.linalg.inv(cam2world[i])).float()
        pc = p @ w2c[:3, :3].T + w2c[:3, 3]
        k = intrinsics[i]
        z = pc[:, 2]
        front = z > 1e-6
        u = (k.fx * pc[:, 0] / z.clamp(min=1e-6) + k.cx).floor().long()
        v = (k.fy * pc[:, 1] / z.clamp(min=1e-6) + k.cy).floor().long()
        inside = front & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
        idx = inside.nonzero().squeeze(1)
        bg = masks[i][v[idx], u[idx]]
        count[idx[bg]] += 1
    return count >= min_views


def carved_cells(vertex_carved: torch.Tensor) -> torch.Tensor:
    """Cells (R-1)^3 whose 8 corners are all carved, then shrunk by one cell (a safety margin)."""
    v = vertex_carved.float()[None, None]
    cell = -F.max_pool3d(-v, kernel_size=2, stride=1)  # min over the corners
    keep = F.max_pool3d(1 - cell, kernel_size=3, stride=1, padding=1)  # dilate the uncarved
    return (keep < 0.5)[0, 0]
