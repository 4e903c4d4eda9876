"""Camera rays for the NeRF engine: pixel centres at +0.5, OpenCV distortion undone."""

from __future__ import annotations

import numpy as np

from flynerf.shared.messages import Intrinsics

__all__ = ["undistort", "camera_dirs", "image_rays", "project"]


def undistort(x: np.ndarray, y: np.ndarray, dist, iters: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates with OpenCV k1 k2 p1 p2 distortion removed (fixed point)."""
    k1, k2, p1, p2 = dist
    xu, yu = x.copy(), y.copy()
    for _ in range(iters):
        r2 = xu * xu + yu * yu
        radial = 1 + k1 * r2 + k2 * r2 * r2
        dx = 2 * p1 * xu * yu + p2 * (r2 + 2 * xu * xu)
        dy = p1 * (r2 + 2 * yu * yu) + 2 * p2 * xu * yu
        xu = (x - dx) / radial
        yu = (y - dy) / radial
    return xu, yu


def camera_dirs(intr: Intrinsics, px: np.ndarray | None = None, py: np.ndarray | None = None) -> np.ndarray:
    """Unnormalised camera-frame directions (z = 1) through pixels, shape (H*W, 3) by default."""
    if px is None:
        yy, xx = np.mgrid[0 : intr.height, 0 : intr.width]
        px, py = xx.reshape(-1) + 0.5, yy.reshape(-1) + 0.5
    x = (np.asarray(px, np.float64) - intr.cx) / intr.fx
    y = (np.asarray(py, np.float64) - intr.cy) / intr.fy
    if intr.distortion is not None:
        x, y = undistort(x, y, intr.distortion)
    return np.stack([x, y, np.ones_like(x)], -1)


def image_rays(c2w: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """World origins and unit directions (H*W, 3) float32 for one OpenCV camera."""
    d = camera_dirs(intr) @ np.asarray(c2w, np.float64)[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(np.asarray(c2w, np.float64)[:3, 3], d.shape)
    return o.astype(np.float32), d.astype(np.float32)


def project(points: np.ndarray, c2w: np.ndarray, k: Intrinsics):
    """World ``points`` (P, 3) in OpenCV camera ``c2w``: pixel coordinates (u, v; pixel centres at
    +0.5, the inverse of :func:`image_rays`, distortion included), distance and camera-frame z."""
    xc = (points - c2w[:3, 3]) @ c2w[:3, :3]
    z = xc[:, 2]
    zs = np.where(z > 1e-6, z, 1e-6)
    x, y = xc[:, 0] / zs, xc[:, 1] / zs
    if k.distortion is not None:
        k1, k2, p1, p2 = k.distortion
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2
        x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
    return k.fx * x + k.cx, k.fy * y + k.cy, np.linalg.norm(xc, axis=1), z
