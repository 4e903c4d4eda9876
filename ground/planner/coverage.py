"""View coverage: how much of what a candidate would see the NeRF's training views saw.

The evaluator judges a render by its look alone, and on scenes unlike its training data it
misses whole kinds of failure: on the simulator's ``tower_yard`` test scene it scored sharp,
correct top-down views of flat ground (30 dB) near 0 and foggy horizon views (12 dB) near 1
(Spearman of its probability with the true PSNR at the demo's candidates: 0.10). The NeRF
itself knows where it was shown. Every pixel of a candidate's render lands on a surface point
(at the rendered depth); that point is **covered** when at least ``min_views`` training
cameras see it:

* inside their frame (projected through their pinhole and, if given, Brown-Conrady distortion);
* not hidden: the training view's own rendered depth at that pixel agrees with the point's
  distance within ``depth_tol`` (relative);
* from no farther than ``max_distance_ratio`` times the candidate's distance: a view from
  much farther never resolved the detail a closer one shows.

A candidate's coverage is the fraction of its pixels covered. Measured on the three demo
missions' flight-I NeRFs (Spearman with the true PSNR, 60 candidates / 40 held-out poses each):
courtyard 0.55 / 0.75, tower_yard 0.82 / 0.85, monument 0.73 / 0.48.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flynerf.ground.nerf.rays import image_rays, project
from flynerf.shared.messages import Intrinsics

__all__ = ["CoverageConfig", "ViewCoverage"]


@dataclass(frozen=True)
class CoverageConfig:
    min_views: int = 2
    depth_tol: float = 0.1
    max_distance_ratio: float = 2.0
    max_width: int = 160
    """training views' depth maps are rendered at most this wide (the test is per pixel of the
    candidate; the training depth only needs to say what is in front)"""
    max_angle_deg: float | None = None
    """a training view counts only if its ray to the point is within this angle of the
    candidate's (None: from any direction)"""

    def __post_init__(self):
        if self.max_angle_deg is not None and not 0.0 < self.max_angle_deg <= 180.0:
            raise ValueError(f"max_angle_deg must lie in (0, 180] degrees, or None for any direction, "
                             f"got {self.max_angle_deg}")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def _scaled(k: Intrinsics, width: int) -> Intrinsics:
    return k if k.width <= width else k.scaled(width / k.width)


class ViewCoverage:
    """The training views (OpenCV camera-to-world, intrinsics) and their rendered depth maps
    (distance along each pixel's ray, as :func:`flynerf.ground.nerf.render.render_view` gives)."""

    def __init__(self, cam2worlds, intrinsics: list[Intrinsics], depths: list[np.ndarray],
                 cfg: CoverageConfig = CoverageConfig()):
        if not (len(cam2worlds) == len(intrinsics) == len(depths)):
            raise ValueError(f"need one intrinsics and one depth map per view: got {len(cam2worlds)} poses, "
                             f"{len(intrinsics)} intrinsics, {len(depths)} depth maps")
        for i, (k, d) in enumerate(zip(intrinsics, depths)):
            if np.shape(d) != (k.height, k.width):
                raise ValueError(f"view {i}: depth map of shape {np.shape(d)}, its camera is {k.width}x{k.height}")
        self.cams = [np.asarray(c, float) for c in cam2worlds]
        self.intrinsics = list(intrinsics)
        self.depths = [np.asarray(d, float) for d in depths]
        self.cfg = cfg
        self._packed = None  # the views as the compiled test takes them, packed on first use

    @classmethod
    def from_model(cls, model, cam2worlds, intrinsics: list[Intrinsics], cfg: CoverageConfig = CoverageConfig()):
        """Render each training view's depth with ``model`` (at most ``cfg.max_width`` wide)."""
        from flynerf.ground.nerf.render import render_view

        ks = [_scaled(k, cfg.max_width) for k in intrinsics]
        depths = [render_view(model, np.asarray(c, float), k).depth.reshape(k.height, k.width)
                  for c, k in zip(cam2worlds, ks)]
        return cls(cam2worlds, ks, depths, cfg)

    def visible(self, points: np.ndarray, distance: np.ndarray, origin=None):
        """Per training view, which world points (P, 3) it sees: yields (view index, seen mask
        (P,), u, v) — the points' pixel coordinates in that view — for every view; ``distance``
        and ``origin`` as :meth:`views_seeing` takes them."""
        seen, u, v = self.visible_arrays(points, distance, origin)
        for i in range(len(self.cams)):
            yield i, seen[i], u[i], v[i]

    def visible_arrays(self, points: np.ndarray, distance: np.ndarray, origin=None):
        """:meth:`visible` for every view at once, in one compiled pass: seen (V, P) bool, u and
        v (V, P). (:meth:`visible_reference` is the same test in NumPy.)"""
        from ._visibility import seen_in_views

        c = self.cfg
        if c.max_angle_deg is not None and origin is None:
            raise ValueError("max_angle_deg needs the candidate's centre (origin) to compare directions")
        cos_max = None if c.max_angle_deg is None else float(np.cos(np.radians(c.max_angle_deg)))
        return seen_in_views(points, distance, origin, self.packed(), c.depth_tol, c.max_distance_ratio, cos_max)

    def packed(self):
        """The views as the compiled test takes them (:class:`._visibility.PackedViews`), packed once."""
        from ._visibility import PackedViews

        if self._packed is None:
            self._packed = PackedViews(self.cams, self.intrinsics, self.depths)
        return self._packed

    def visible_reference(self, points: np.ndarray, distance: np.ndarray, origin=None):
        """:meth:`visible`, one view at a time in NumPy."""
        points = np.asarray(points, float).reshape(-1, 3)
        distance = np.asarray(distance, float).reshape(-1)
        c = self.cfg
        if c.max_angle_deg is not None:
            if origin is None:
                raise ValueError("max_angle_deg needs the candidate's centre (origin) to compare directions")
            mine = _unit(points - np.asarray(origin, float).reshape(1, 3))
            cos_max = np.cos(np.radians(c.max_angle_deg))
        for i, (c2w, k, depth) in enumerate(zip(self.cams, self.intrinsics, self.depths)):
            u, v, r, z = project(points, c2w, k)
            inside = (z > 1e-3) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
            ui = np.clip(u, 0, k.width - 1).astype(np.int64)
            vi = np.clip(v, 0, k.height - 1).astype(np.int64)
            seen = inside & (np.abs(depth[vi, ui] - r) <= c.depth_tol * r) & (r <= c.max_distance_ratio * distance)
            if c.max_angle_deg is not None:  # the view's ray to each point is (points - centre) / r
                seen &= np.einsum("ij,ij->i", mine, points - c2w[:3, 3]) >= cos_max * r
            yield i, seen, u, v

    def views_seeing(self, points: np.ndarray, distance: np.ndarray, origin=None) -> np.ndarray:
        """How many training views see each world point (P, 3), ``distance`` (P,) being how far
        the candidate is from it; with ``cfg.max_angle_deg``, the candidate's centre ``origin``
        (3,) gives its rays' directions."""
        return self.visible_arrays(points, distance, origin)[0].sum(0, dtype=np.int32)

    def fraction(self, cam2world: np.ndarray, intr: Intrinsics, depth: np.ndarray) -> float:
        """Covered fraction of a candidate's pixels, from its rendered ``depth`` (H*W or H, W)."""
        depth = np.asarray(depth, float).reshape(-1)
        if depth.size != intr.width * intr.height:
            raise ValueError(f"depth of {depth.size} values for a {intr.width}x{intr.height} camera")
        o, d = image_rays(np.asarray(cam2world, float), intr)
        points = o.astype(float) + d.astype(float) * depth[:, None]
        seen = self.views_seeing(points, depth, origin=np.asarray(cam2world, float)[:3, 3])
        return float(np.mean(seen >= self.cfg.min_views))
