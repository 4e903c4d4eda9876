"""Trilinear interpolation of a dense vertex grid, fast (``embedding_bag``) and reference.

The grid holds ``C`` values at each of ``R^3`` vertices spanning [-bound, bound]^3 (vertex 0 at
-bound, vertex R-1 at +bound), stored as a table (R^3, C) so that ``embedding_bag`` computes
the 8-corner weighted sum without materialising the corners, and its gradient is sparse: only
the rows a batch touched. ``trilinear_reference`` is the obvious version the fast one is
tested against.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["corner_indices", "trilinear", "trilinear_reference"]


def corner_indices(x: torch.Tensor, res: int, bound: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Row indices (P, 8) of the 8 surrounding vertices and their trilinear weights (P, 8).

    Corner k = 4i + 2j + l is vertex (x0 + i, y0 + j, z0 + l)."""
    u = (x + bound) * ((res - 1) / (2 * bound))
    u = u.clamp(0, res - 1)
    i0 = u.floor().clamp(max=res - 2)
    f = u - i0
    i0 = i0.long()
    base = (i0[:, 0] * res + i0[:, 1]) * res + i0[:, 2]
    step = torch.tensor([0, 1, res, res + 1, res * res, res * res + 1, res * res + res, res * res + res + 1],
                        device=x.device)
    rows = base[:, None] + step[None]
    fx, fy, fz = f[:, 0:1], f[:, 1:2], f[:, 2:3]
    wx = torch.cat([1 - fx, fx], 1)  # (P, 2)
    wy = torch.cat([1 - fy, fy], 1)
    wz = torch.cat([1 - fz, fz], 1)
    w = (wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]).reshape(-1, 8)
    return rows, w


def trilinear(table: torch.Tensor, x: torch.Tensor, res: int, bound: float) -> torch.Tensor:
    """Values (P, C) of the grid ``table`` (res^3, C) at points ``x`` (P, 3)."""
    rows, w = corner_indices(x, res, bound)
    return F.embedding_bag(rows, table, per_sample_weights=w, mode="sum")


def trilinear_reference(grid: torch.Tensor, x: torch.Tensor, bound: float) -> torch.Tensor:
    """The same from a (C, R, R, R) grid with ``grid_sample`` (axes: x -> dim 1, y -> 2, z -> 3)."""
    # grid_sample wants (N, C, D, H, W) and coordinates ordered (W, H, D) = (z, y, x)
    g = x[:, [2, 1, 0]] / bound
    out = F.grid_sample(grid[None], g[None, :, None, None, :], mode="bilinear", align_corners=True)
    return out[0, :, :, 0, 0].T
