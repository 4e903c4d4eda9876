"""Exports of a trained model in the dataset's world frame: a coloured point cloud and a mesh.

* **Point cloud**: the training views are rendered at their own poses; every pixel whose ray
  is nearly opaque (accumulation > ``min_acc``) gives a point at its expected depth with its
  rendered colour. Points outside the region of interest (the unit cube of normalised
  coordinates) are dropped, then a seeded random subset of ``max_points`` is kept.
* **Mesh**: marching cubes (scikit-image) over the density grid at the level where one voxel
  of that density is ``level_alpha`` opaque, restricted to the region of interest; vertex
  colours are the field's view-independent colour there.

Both are written as binary PLY (plyfile), which MeshLab and Open3D open.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from plyfile import PlyData, PlyElement
from skimage.measure import marching_cubes

from .data import NerfDataset
from .model import NerfModel
from .rays import image_rays
from .render import render_view
from .sh import C0

__all__ = ["point_cloud", "mesh", "write_point_cloud", "write_mesh"]


def point_cloud(model: NerfModel, ds: NerfDataset, max_points: int = 200_000, min_acc: float = 0.9,
                views: int | None = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3) world, colours (N, 3) uint8)."""
    idx = ds.train_idx if views is None else ds.train_idx[np.linspace(0, len(ds.train_idx) - 1, min(views, len(ds.train_idx))).round().astype(int)]
    pts, cols = [], []
    for i in idx:
        v = render_view(model, ds.cam2world[i], ds.intrinsics[i])
        o, d = image_rays(ds.cam2world[i], ds.intrinsics[i])
        ok = v.acc.reshape(-1) > min_acc
        p = o[ok] + d[ok] * v.depth.reshape(-1, 1)[ok]
        pts.append(p)
        cols.append(v.rgb.reshape(-1, 3)[ok])
    p = np.concatenate(pts) if pts else np.zeros((0, 3), np.float32)
    c = np.concatenate(cols) if cols else np.zeros((0, 3), np.float32)
    pn = model.norm.to_norm(torch.from_numpy(p)).numpy() / np.asarray(model.norm.extent)
    inside = np.all(np.abs(pn) <= 1.0, axis=1)
    p, c = p[inside], c[inside]
    if len(p) > max_points:
        keep = np.random.default_rng(seed).choice(len(p), max_points, replace=False)
        p, c = p[keep], c[keep]
    return p.astype(np.float32), (np.clip(c, 0, 1) * 255 + 0.5).astype(np.uint8)


@torch.no_grad()
def mesh(model: NerfModel, level_alpha: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3) world, faces (F, 3), colours (V, 3) uint8) by marching cubes."""
    f = model.field
    sigma = f.vertex_density().cpu().numpy()
    r = f.res
    if f.contracted:  # the box of interest: the grid's middle inner_share
        lo = max(int(np.floor((r - 1) * (2.0 - model.norm.inner_scale) / 4.0)), 0)
        hi = r - lo
        sigma = sigma[lo:hi, lo:hi, lo:hi]
        origin, span = -2.0 + 4.0 * lo / (r - 1), 4.0 / (r - 1)
    else:
        origin, span = -1.0, 2.0 / (r - 1)
    level = -np.log(1 - level_alpha) / span  # density that makes one voxel level_alpha opaque
    if not (sigma.min() < level < sigma.max()):
        raise ValueError("the density grid never crosses the mesh level: nothing to mesh (train longer?)")
    verts, faces, _, _ = marching_cubes(sigma, level=level)
    xg = torch.from_numpy((origin + verts * span).astype(np.float32))
    rows, w = f.corners(xg.to(f.device))
    raw = torch.nn.functional.embedding_bag(rows, f.colour.detach(), per_sample_weights=w, mode="sum")
    rgb = torch.sigmoid(raw.view(-1, 3, f.n_sh)[:, :, 0] * C0).cpu().numpy()
    world = model.norm.to_world(model.norm.grid_to_norm(xg)).numpy()
    return world.astype(np.float32), faces.astype(np.int32), (rgb * 255 + 0.5).astype(np.uint8)


def write_point_cloud(path: Path, points: np.ndarray, colours: np.ndarray) -> None:
    v = np.empty(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    v["x"], v["y"], v["z"] = points.T
    v["red"], v["green"], v["blue"] = colours.T
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    PlyData([PlyElement.describe(v, "vertex")]).write(str(path))


def write_mesh(path: Path, verts: np.ndarray, faces: np.ndarray, colours: np.ndarray) -> None:
    v = np.empty(len(verts), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    v["x"], v["y"], v["z"] = verts.T
    v["red"], v["green"], v["blue"] = colours.T
    f = np.empty(len(faces), dtype=[("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = faces
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")]).write(str(path))
