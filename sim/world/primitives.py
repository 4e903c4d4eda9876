"""Analytic ray-primitive intersection, vectorised over rays.

Every primitive answers three questions: ``intersect(o, d) -> t`` (distance along each ray,
``inf`` where it misses; rays of shape (..., 3), ``d`` unit length), ``surface(p) -> (normal,
uv)`` at hit points (``uv`` in metres along the surface, for texturing), and ``aabb`` (its
world bounding box, for culling). Boxes may be turned about the vertical axis; cylinders
stand upright.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Material", "Box", "Cylinder", "Sphere", "Primitive"]

_EPS = 1e-4


@dataclass(frozen=True)
class Material:
    """A surface: ``texture`` names one in :mod:`.textures`, tiled every ``scale_m`` metres."""

    texture: str = "solid"
    scale_m: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Box:
    """A box of ``size`` (x, y, z) centred at ``center``, turned ``yaw_deg`` about +z."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    material: Material = field(default_factory=Material)
    yaw_deg: float = 0.0

    def _rot(self) -> np.ndarray:
        a = np.radians(self.yaw_deg)
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # local -> world

    @property
    def aabb(self) -> np.ndarray:
        half = np.abs(self._rot()) @ (np.asarray(self.size) / 2)
        c = np.asarray(self.center, dtype=float)
        return np.stack([c - half, c + half])

    def _local(self, p: np.ndarray) -> np.ndarray:
        return (p - np.asarray(self.center, dtype=p.dtype)) @ self._rot().astype(p.dtype)

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        r = self._rot().astype(o.dtype)
        lo = self._local(o)
        ld = d @ r
        half = np.asarray(self.size, dtype=o.dtype) / 2
        ld = np.where(np.abs(ld) < 1e-9, np.where(ld < 0, -1e-9, 1e-9), ld).astype(o.dtype)
        inv = 1.0 / ld
        t1 = (-half - lo) * inv
        t2 = (half - lo) * inv
        lo_t, hi_t = np.minimum(t1, t2), np.maximum(t1, t2)
        tmin = np.maximum(np.maximum(lo_t[..., 0], lo_t[..., 1]), lo_t[..., 2])
        tmax = np.minimum(np.minimum(hi_t[..., 0], hi_t[..., 1]), hi_t[..., 2])
        t = np.where(tmin > _EPS, tmin, tmax)  # from inside: the exit
        return np.where((tmax >= tmin) & (t > _EPS), t, np.inf)

    def surface(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lp = self._local(p)
        half = np.asarray(self.size, dtype=p.dtype) / 2
        face = np.argmax(np.abs(lp) / half, axis=-1)
        n_local = np.zeros_like(lp)
        np.put_along_axis(n_local, face[..., None], np.take_along_axis(np.sign(lp), face[..., None], -1), -1)
        # uv: the two local axes across the face (x faces: y, z; y faces: x, z; z faces: x, y)
        ua = np.array([1, 0, 0])[face]
        va = np.array([2, 2, 1])[face]
        u = np.take_along_axis(lp, ua[..., None], -1)[..., 0] + np.take_along_axis(
            np.broadcast_to(half, lp.shape), ua[..., None], -1)[..., 0]
        v = np.take_along_axis(lp, va[..., None], -1)[..., 0] + self.center[2]
        return n_local @ self._rot().T.astype(p.dtype), np.stack([u, v], -1)


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder: base centre ``(x, y, z0)``, ``radius``, ``height``."""

    base: tuple[float, float, float]
    radius: float
    height: float
    material: Material = field(default_factory=Material)

    @property
    def aabb(self) -> np.ndarray:
        x, y, z = self.base
        r = self.radius
        return np.array([[x - r, y - r, z], [x + r, y + r, z + self.height]])

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        bx, by, z0 = self.base
        z1 = z0 + self.height
        ox, oy, oz = o[..., 0] - bx, o[..., 1] - by, o[..., 2]
        dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
        a = dx * dx + dy * dy
        b = 2 * (ox * dx + oy * dy)
        c = ox * ox + oy * oy - self.radius**2
        disc = b * b - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.sqrt(np.maximum(disc, 0))
            ta = (-b - sq) / (2 * a)
            tb = (-b + sq) / (2 * a)
            best = np.full(o.shape[:-1], np.inf, dtype=o.dtype)
            for t in (ta, tb):
                z = oz + t * dz
                ok = (disc >= 0) & (a > 1e-12) & (t > _EPS) & (z >= z0) & (z <= z1)
                best = np.where(ok & (t < best), t, best)
            for zc in (z0, z1):
                t = (zc - oz) / dz
                px, py = ox + t * dx, oy + t * dy
                ok = (t > _EPS) & (px * px + py * py <= self.radius**2)
                best = np.where(ok & (t < best), t, best)
        return best

    def surface(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        bx, by, z0 = self.base
        rx, ry, z = p[..., 0] - bx, p[..., 1] - by, p[..., 2]
        on_cap = (np.abs(z - z0) < 1e-3) | (np.abs(z - z0 - self.height) < 1e-3)
        on_cap &= rx * rx + ry * ry < (self.radius * 0.999) ** 2
        rr = np.maximum(np.sqrt(rx * rx + ry * ry), 1e-9)
        side_n = np.stack([rx / rr, ry / rr, np.zeros_like(rr)], -1)
        cap_n = np.zeros_like(p)
        cap_n[..., 2] = np.where(z > z0 + self.height / 2, 1.0, -1.0)
        n = np.where(on_cap[..., None], cap_n, side_n)
        uv_side = np.stack([np.arctan2(ry, rx) * self.radius, z], -1)
        uv = np.where(on_cap[..., None], np.stack([rx, ry], -1), uv_side)
        return n, uv


@dataclass(frozen=True)
class Sphere:
    center: tuple[float, float, float]
    radius: float
    material: Material = field(default_factory=Material)

    @property
    def aabb(self) -> np.ndarray:
        c = np.asarray(self.center, dtype=float)
        return np.stack([c - self.radius, c + self.radius])

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        oc = o - np.asarray(self.center, dtype=o.dtype)
        b = np.einsum("...i,...i->...", oc, d)
        c = np.einsum("...i,...i->...", oc, oc) - self.radius**2
        disc = b * b - c
        sq = np.sqrt(np.maximum(disc, 0))
        t0, t1 = -b - sq, -b + sq
        t = np.where(t0 > _EPS, t0, t1)
        return np.where((disc >= 0) & (t > _EPS), t, np.inf)

    def surface(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = (p - np.asarray(self.center, dtype=p.dtype)) / self.radius
        uv = np.stack([np.arctan2(n[..., 1], n[..., 0]) * self.radius, np.arcsin(np.clip(n[..., 2], -1, 1)) * self.radius], -1)
        return n, uv


Primitive = Box | Cylinder | Sphere
