"""Obstacles as the NeRF sees them: a voxel map of its density over the flight volume.

The planner knows nothing of the simulator's primitives: a cell is *occupied* when the NeRF's
density makes a cell-sized step ``alpha`` opaque (``1 - exp(-sigma * step) >= alpha``), and
the clearance of a point is its distance to the nearest occupied cell (an exact Euclidean
distance transform). Points outside the map are treated as having no clearance: the map covers
the whole flight volume, and the geofence is checked beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import ndimage

__all__ = ["OccupancyMap", "nerf_density_fn"]

DensityFn = Callable[[np.ndarray], np.ndarray]  # world points (N, 3) -> opacity of one cell-step (N,)


@dataclass
class OccupancyMap:
    lo: np.ndarray  #: world position of cell (0, 0, 0)'s centre
    cell_m: float
    occupied: np.ndarray  #: (nx, ny, nz) bool
    clearance_m: np.ndarray  #: (nx, ny, nz) distance to the nearest occupied cell centre

    FILE = "occupancy.npz"

    def save(self, root) -> Path:
        path = Path(root) / self.FILE
        np.savez_compressed(path, lo=self.lo, cell_m=self.cell_m, occupied=self.occupied)
        return path

    @classmethod
    def load(cls, root) -> "OccupancyMap":
        z = np.load(Path(root) / cls.FILE)
        return cls.from_occupied(z["lo"], float(z["cell_m"]), z["occupied"])

    @classmethod
    def from_occupied(cls, lo, cell_m: float, occupied: np.ndarray) -> "OccupancyMap":
        occupied = np.asarray(occupied, dtype=bool)
        if occupied.any():
            dist = ndimage.distance_transform_edt(~occupied) * cell_m
        else:
            dist = np.full(occupied.shape, np.inf)
        return cls(np.asarray(lo, float), float(cell_m), occupied, dist)

    def with_boxes(self, boxes) -> "OccupancyMap":
        """This map with every cell whose centre lies in one of ``boxes`` ((lo xyz, hi xyz)
        pairs, world metres: keep-out zones) occupied, so no candidate or leg goes there."""
        if not len(boxes):
            return self
        idx = np.indices(self.occupied.shape).reshape(3, -1).T
        centres = self.lo + idx * self.cell_m
        occ = self.occupied.copy().reshape(-1)
        for lo, hi in boxes:
            occ |= np.all((centres >= np.asarray(lo, float)) & (centres <= np.asarray(hi, float)), axis=1)
        return OccupancyMap.from_occupied(self.lo, self.cell_m, occ.reshape(self.occupied.shape))

    @classmethod
    def from_density(cls, alpha_fn: DensityFn, lo, hi, cell_m: float = 0.5, alpha: float = 0.5,
                     samples_per_cell: int = 2, region=None) -> "OccupancyMap":
        """Sample ``alpha_fn`` (opacity of one cell-sized step at each point) on a
        ``samples_per_cell``^3 lattice inside every cell; a cell is occupied when its largest
        sample reaches ``alpha``. With ``region`` (lo, hi), only cells inside it can be
        occupied: beyond the reconstructed region a NeRF's density is a coarse, contracted
        background model (floaters near the cameras, sky), not geometry to plan around."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if np.any(hi <= lo) or cell_m <= 0:
            raise ValueError(f"occupancy map needs lo < hi and cell_m > 0, got {lo}, {hi}, {cell_m}")
        shape = np.maximum(1, np.ceil((hi - lo) / cell_m).astype(int))
        k = samples_per_cell
        sub = (np.arange(k) + 0.5) / k * cell_m
        axes = [lo[i] + np.add.outer(np.arange(shape[i]) * cell_m, sub).ravel() for i in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        a = np.empty(len(pts), np.float32)
        for s in range(0, len(pts), 1 << 18):
            a[s : s + (1 << 18)] = alpha_fn(pts[s : s + (1 << 18)])
        a = a.reshape(shape[0], k, shape[1], k, shape[2], k).max(axis=(1, 3, 5))
        occ = a >= alpha
        if region is not None:
            rlo, rhi = np.asarray(region[0], float), np.asarray(region[1], float)
            centres = [lo[i] + (np.arange(shape[i]) + 0.5) * cell_m for i in range(3)]
            inside = [(c >= rlo[i]) & (c <= rhi[i]) for i, c in enumerate(centres)]
            occ &= inside[0][:, None, None] & inside[1][None, :, None] & inside[2][None, None, :]
        return cls.from_occupied(lo + 0.5 * cell_m, cell_m, occ)

    def cells(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Each point's cell (N x 3 indices) and whether the point lies in the map. A cell
        holds the points within half a cell of its centre, and the map's own faces belong to
        its border cells: a point on the flight volume's far face (which the map ends at) is
        in the map. (Before, the nearest-centre index of such a point fell one past the last
        cell, so every candidate on the volume's +x and +y faces had no clearance and was
        rejected as an obstacle: 68 of the demo lattice's 324.)"""
        p = np.atleast_2d(np.asarray(points, float))
        n = np.array(self.occupied.shape)
        edge = self.lo - 0.5 * self.cell_m
        u = (p - edge) / self.cell_m
        eps = 1e-6
        inside = np.all((u >= -eps) & (u <= n + eps), axis=1)
        return np.clip(np.floor(u).astype(int), 0, n - 1), inside

    def clearance(self, points) -> np.ndarray:
        """Clearance (m) at each point (nearest cell); 0 outside the map."""
        idx, inside = self.cells(points)
        out = np.zeros(len(idx))
        i = idx[inside]
        out[inside] = self.clearance_m[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def is_free(self, points, margin_m: float) -> np.ndarray:
        return self.clearance(points) >= margin_m

    def segment_free(self, a, b, margin_m: float) -> bool:
        """Whether every point of the segment a-b keeps ``margin_m`` of clearance."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * self.cell_m))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        return bool(np.all(self.is_free(a + t * (b - a), margin_m)))


def nerf_density_fn(model, cell_m: float) -> DensityFn:
    """Opacity of one ``cell_m`` step through a trained :class:`NerfModel`'s density at world
    points (density is per normalised unit, so the step is ``cell_m / half_size``)."""
    import torch

    step = cell_m / model.norm.half_size

    def fn(points: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = model.norm.norm_to_grid(model.norm.to_norm(torch.as_tensor(points, dtype=torch.float32)))
            sigma = model.field.density_only(x.contiguous())
        return (1.0 - torch.exp(-sigma * step)).numpy()

    return fn
