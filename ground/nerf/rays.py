"""Camera rays for the NeRF engine: pixel centres at +0.5, OpenCV distortion undone."""

from __future__ import annotations

import numpy as np

from flynerf.shared.geometry import distort, undistort
from flynerf.shared.messages import Intrinsics

__all__ = ["undistort", "camera_dirs", "image_rays", "pixel_rays", "contrast_edges", "SUBPIXEL_OFFSETS", "subpixel_offsets", "subpixel_rays", "project"]

#: sub-pixel sample positions (from the pixel's corner) of adaptive anti-aliasing, by how many
#: rays are added to the centre one: 4, the rotated-grid pattern; 3, a triangle about the
#: centre; 2, the diagonal's quarter points; 8, the 3 x 3 grid of sixths but its centre
SUBPIXEL_OFFSETS = {8: np.array([(x, y) for y in (1 / 6, 0.5, 5 / 6) for x in (1 / 6, 0.5, 5 / 6) if (x, y) != (0.5, 0.5)]),
                    4: np.array([(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)]),
                    3: np.array([(0.5, 0.2), (0.24, 0.65), (0.76, 0.65)]),
                    2: np.array([(0.25, 0.25), (0.75, 0.75)])}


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
    return pixel_rays(c2w, intr)


def subpixel_offsets(n: int) -> np.ndarray:
    """The (n, 2) sub-pixel positions of :data:`SUBPIXEL_OFFSETS` for ``n`` added rays."""
    if n not in SUBPIXEL_OFFSETS:
        raise ValueError(f"anti-aliasing adds 2, 3, 4 or 8 sub-pixel rays, not {n}")
    return SUBPIXEL_OFFSETS[n]


def pixel_rays(c2w: np.ndarray, intr: Intrinsics, px: np.ndarray | None = None,
               py: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World origins and unit directions (N, 3) float32 through image points (px, py) (pixel
    coordinates; the centre of pixel (i, j) is (i + 0.5, j + 0.5); default every pixel centre),
    distortion included."""
    d = camera_dirs(intr, px, py) @ np.asarray(c2w, np.float64)[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(np.asarray(c2w, np.float64)[:3, 3], d.shape)
    return o.astype(np.float32), d.astype(np.float32)


def subpixel_rays(c2w: np.ndarray, intr: Intrinsics, pixels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` sub-pixel rays (:func:`subpixel_offsets`) of each pixel in ``pixels`` (flat
    indices, row-major): origins and directions (len(pixels) * n, 3), a pixel's rays together."""
    offs = subpixel_offsets(n)
    yy, xx = np.divmod(np.asarray(pixels), intr.width)
    return pixel_rays(c2w, intr, (xx[:, None] + offs[None, :, 0]).reshape(-1), (yy[:, None] + offs[None, :, 1]).reshape(-1))


def contrast_edges(rgb: np.ndarray, contrast: float) -> np.ndarray:
    """(H, W) bool: pixels whose 3x3 neighbourhood spans more than ``contrast`` in some colour
    channel — silhouettes and hard texture edges, where one ray a pixel aliases."""
    from scipy import ndimage

    rgb = np.asarray(rgb, np.float32)
    span = ndimage.maximum_filter(rgb, size=(3, 3, 1), mode="nearest") - ndimage.minimum_filter(rgb, size=(3, 3, 1), mode="nearest")
    return span.max(-1) > contrast


def project(points: np.ndarray, c2w: np.ndarray, k: Intrinsics):
    """World ``points`` (P, 3) in OpenCV camera ``c2w``: pixel coordinates (u, v; pixel centres at
    +0.5, the inverse of :func:`image_rays`, distortion included), distance and camera-frame z."""
    xc = (points - c2w[:3, 3]) @ c2w[:3, :3]
    z = xc[:, 2]
    zs = np.where(z > 1e-6, z, 1e-6)
    x, y = xc[:, 0] / zs, xc[:, 1] / zs
    if k.distortion is not None:
        x, y = distort(x, y, k.distortion)
    return k.fx * x + k.cx, k.fy * y + k.cy, np.linalg.norm(xc, axis=1), z
