"""The ground-truth renderer: vectorised ray casting of a :class:`Scene` (numpy).

``render(scene, cam2world, intrinsics)`` gives colour in [0, 1] and metric z-depth (along the
optical axis, ``inf`` for sky) for an OpenCV camera-to-world pose in the world frame. Pixel
centres are at integer + 0.5 (as nerfstudio samples them).

Anti-aliasing is adaptive and deterministic: every pixel's centre ray is traced; pixels on a
geometric edge (a neighbour hit another surface, or lies at a very different depth) get
``edge_spp`` more rays on a fixed rotated grid and are averaged; texture aliasing is handled by
mip-mapping (:class:`.textures.MipTexture`). Depth always comes from the centre ray. Cast
shadows come from a per-scene shadow map (an orthographic depth map seen from the sun,
2 cm texels, sampled with 2x2 percentage-closer filtering). Each primitive is tested only
against rays inside its projected bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

from .scene import Scene
from .textures import mip_texture

__all__ = ["RenderOutput", "render", "camera_rays", "trace"]

#: extra sub-pixel offsets for edge pixels (rotated grid), in pixels from the pixel corner
EDGE_OFFSETS = np.array([(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)])
GROUND, SKY = -1, -2


@dataclass
class RenderOutput:
    rgb: np.ndarray  #: (H, W, 3) float32 in [0, 1]
    depth_m: np.ndarray  #: (H, W) float32 z-depth, inf where the centre ray sees sky
    hit: np.ndarray  #: (H, W) int16: primitive index, -1 ground, -2 sky (centre ray)
    alpha: np.ndarray  #: (H, W) float32: fraction of the pixel's rays that hit a surface


def camera_rays(cam2world: np.ndarray, intr: Intrinsics, px: np.ndarray, py: np.ndarray):
    """Unit world rays through image points (px, py) in pixels (pixel centres at +0.5), the
    intrinsics' OpenCV distortion (if any) undone.

    Returns origins (N, 3), directions (N, 3) and the camera-z of each unit direction (N,)."""
    c2w = np.asarray(cam2world, dtype=np.float64)
    x = (np.asarray(px, np.float64) - intr.cx) / intr.fx
    y = (np.asarray(py, np.float64) - intr.cy) / intr.fy
    if intr.distortion is not None:
        x, y = geometry.undistort(x, y, intr.distortion)
    dirs = np.stack([x, y, np.ones_like(x)], -1)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    d = (dirs @ c2w[:3, :3].T).astype(np.float32)
    o = np.broadcast_to(c2w[:3, 3].astype(np.float32), d.shape)
    return o, d, dirs[:, 2].astype(np.float32)


def _screen_box(aabb: np.ndarray, w2c: np.ndarray, intr: Intrinsics):
    """Pixel rectangle (x0, x1, y0, y1) holding a world box's projection; None when the box is
    behind the camera; the whole image when it reaches behind the camera plane."""
    corners = np.array([[aabb[i, 0], aabb[j, 1], aabb[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    pc = corners @ w2c[:3, :3].T + w2c[:3, 3]
    if np.all(pc[:, 2] <= 1e-3):
        return None
    if np.any(pc[:, 2] <= 1e-3):
        return -np.inf, np.inf, -np.inf, np.inf
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    if intr.distortion is not None:  # the pinhole rectangle's boundary, distorted (and padded below)
        s = np.linspace(0.0, 1.0, 17)
        x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
        x = np.concatenate([x0 + (x1 - x0) * s, x0 + (x1 - x0) * s, np.full(17, x0), np.full(17, x1)])
        y = np.concatenate([np.full(17, y0), np.full(17, y1), y0 + (y1 - y0) * s, y0 + (y1 - y0) * s])
        x, y = geometry.distort(x, y, intr.distortion)
    pad = 1 if intr.distortion is None else 3
    u = intr.fx * x + intr.cx
    v = intr.fy * y + intr.cy
    if u.max() < 0 or v.max() < 0 or u.min() > intr.width or v.min() > intr.height:
        return None
    return u.min() - pad, u.max() + pad, v.min() - pad, v.max() + pad


def trace(scene: Scene, o: np.ndarray, d: np.ndarray, cull=None):
    """Nearest hit along each ray: distance (N,) (inf = none) and id (N,) (primitive index,
    GROUND or SKY). ``cull`` maps a primitive index to a boolean mask of rays worth testing."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < -1e-6, -o[:, 2] / d[:, 2], np.inf).astype(np.float32)
    gp = o[:, :2] + t[:, None] * d[:, :2]
    ext = scene.ground_extent_m
    t = np.where((np.abs(gp[:, 0]) < ext) & (np.abs(gp[:, 1]) < ext), t, np.inf).astype(np.float32)
    ids = np.where(np.isfinite(t), GROUND, SKY).astype(np.int16)
    for i, prim in enumerate(scene.primitives):
        mask = None if cull is None else cull(i)
        if mask is None:
            ti = prim.intersect(o, d)
            closer = ti < t
            t[closer], ids[closer] = ti[closer], i
            continue
        idx = np.nonzero(mask)[0]
        if not len(idx):
            continue
        ti = prim.intersect(o[idx], d[idx])
        closer = ti < t[idx]
        t[idx[closer]], ids[idx[closer]] = ti[closer], i
    return t, ids


# ----------------------------------------------------------------------------- shadows


@dataclass
class _ShadowMap:
    a: np.ndarray
    b: np.ndarray
    sun: np.ndarray
    origin_ab: np.ndarray
    texel_m: float
    s_top: np.ndarray  # (Na, Nb) along-sun coordinate of the first surface the sun meets

    def lit(self, p: np.ndarray) -> np.ndarray:
        """Fraction of sunlight reaching points p (N, 3), 2x2 percentage-closer filtered."""
        fa = (p @ self.a - self.origin_ab[0]) / self.texel_m - 0.5
        fb = (p @ self.b - self.origin_ab[1]) / self.texel_m - 0.5
        s = p @ self.sun
        ia, ib = np.floor(fa).astype(int), np.floor(fb).astype(int)
        wa, wb = fa - ia, fb - ib
        na, nb = self.s_top.shape
        out = np.zeros(len(p), np.float32)
        bias = 3 * self.texel_m
        for da, db, w in ((0, 0, (1 - wa) * (1 - wb)), (1, 0, wa * (1 - wb)), (0, 1, (1 - wa) * wb), (1, 1, wa * wb)):
            ja, jb = ia + da, ib + db
            inside = (ja >= 0) & (ja < na) & (jb >= 0) & (jb < nb)
            top = np.full(len(p), -np.inf, np.float32)
            top[inside] = self.s_top[ja[inside], jb[inside]]
            out += w * (s >= top - bias)
        return out


@lru_cache(maxsize=16)
def _shadow_map(scene: Scene, texel_m: float = 0.02) -> _ShadowMap:
    sun = scene.sun()
    a = np.cross(sun, [0.0, 0.0, 1.0] if abs(sun[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(sun, a)
    if not scene.primitives:
        return _ShadowMap(a, b, sun, np.zeros(2), texel_m, np.full((1, 1), -np.inf, np.float32))
    boxes = np.stack([p.aabb for p in scene.primitives])
    corners = np.concatenate([boxes[:, [i, j, k], [0, 1, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    ab = np.stack([corners @ a, corners @ b], -1)
    lo, hi = ab.min(0) - 0.1, ab.max(0) + 0.1
    na, nb = (np.ceil((hi - lo) / texel_m)).astype(int)
    s_far = float((corners @ sun).max()) + 1.0
    ga, gb = np.meshgrid((np.arange(na) + 0.5) * texel_m + lo[0], (np.arange(nb) + 0.5) * texel_m + lo[1], indexing="ij")
    o = (ga.reshape(-1, 1) * a + gb.reshape(-1, 1) * b + s_far * sun).astype(np.float32)
    d = np.broadcast_to((-sun).astype(np.float32), o.shape)
    t = np.full(len(o), np.inf, np.float32)
    oa, ob = o @ a, o @ b
    for prim in scene.primitives:
        box = prim.aabb
        cs = np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        ca, cb = cs @ a, cs @ b
        idx = np.nonzero((oa >= ca.min() - texel_m) & (oa <= ca.max() + texel_m)
                         & (ob >= cb.min() - texel_m) & (ob <= cb.max() + texel_m))[0]
        if len(idx):
            t[idx] = np.minimum(t[idx], prim.intersect(o[idx], d[idx]))
    s_top = np.where(np.isfinite(t), s_far - t, -np.inf).astype(np.float32).reshape(na, nb)
    return _ShadowMap(a, b, sun, lo, texel_m, s_top)


# ----------------------------------------------------------------------------- shading


def _sky(scene: Scene, d: np.ndarray) -> np.ndarray:
    up = np.sqrt(np.clip(d[:, 2], 0, 1))[:, None]
    hz, zn = np.asarray(scene.sky_horizon, np.float32), np.asarray(scene.sky_zenith, np.float32)
    glow = np.clip(d @ scene.sun().astype(np.float32), 0, 1) ** 32
    return hz * (1 - up) + zn * up + 0.25 * glow[:, None]


def _shade(scene: Scene, o, d, t, ids, pix_angle: float, shadows: bool) -> np.ndarray:
    """Colour of each ray (N, 3) from its hit."""
    rgb = np.empty((len(t), 3), np.float32)
    sky = ids == SKY
    rgb[sky] = _sky(scene, d[sky])
    sun = scene.sun().astype(np.float32)
    groups = [(GROUND, scene.ground, None)] + [(i, p.material, p) for i, p in enumerate(scene.primitives)]
    parts = []
    for gid, mat, prim in groups:
        idx = np.nonzero(ids == gid)[0]
        if not len(idx):
            continue
        p = o[idx] + t[idx, None] * d[idx]
        if prim is None:
            n = np.zeros_like(p)
            n[:, 2] = 1.0
            uv = p[:, :2]
        else:
            n, uv = prim.surface(p)
            n = n.astype(np.float32)
        cos = np.einsum("ij,ij->i", n, d[idx])
        n = np.where((cos > 0)[:, None], -n, n)  # face the viewer
        footprint = t[idx] * pix_angle / np.maximum(np.abs(cos), 0.25) / mat.scale_m
        alb = mip_texture(mat.texture, scene.seed).sample(uv[:, 0] / mat.scale_m, uv[:, 1] / mat.scale_m, footprint)
        parts.append((idx, p, n, alb * np.asarray(mat.tint, np.float32)))
    if parts:
        idx = np.concatenate([q[0] for q in parts])
        p = np.concatenate([q[1] for q in parts])
        n = np.concatenate([q[2] for q in parts])
        alb = np.concatenate([q[3] for q in parts])
        lam = np.clip(n @ sun, 0, None)
        if shadows:
            lam = lam * _shadow_map(scene).lit(p + n * 0.01)
        rgb[idx] = alb * (scene.ambient + (1 - scene.ambient) * lam)[:, None]
    return rgb


def _edges(ids: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Pixels whose 8-neighbourhood holds another surface or a depth jump of > 5%."""
    e = np.zeros(ids.shape, bool)
    z = np.where(np.isfinite(depth), depth, 1e6)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a_id = ids[max(dy, 0):, max(dx, 0): ids.shape[1] + min(dx, 0)]
        b_id = ids[: ids.shape[0] - dy, max(-dx, 0): ids.shape[1] - max(dx, 0)]
        a_z = z[max(dy, 0):, max(dx, 0): z.shape[1] + min(dx, 0)]
        b_z = z[: z.shape[0] - dy, max(-dx, 0): z.shape[1] - max(dx, 0)]
        diff = (a_id != b_id) | (np.abs(a_z - b_z) > 0.05 * np.minimum(a_z, b_z))
        e[max(dy, 0):, max(dx, 0): ids.shape[1] + min(dx, 0)] |= diff
        e[: ids.shape[0] - dy, max(-dx, 0): ids.shape[1] - max(dx, 0)] |= diff
    return e


def render(scene: Scene, cam2world: np.ndarray, intr: Intrinsics, antialias: bool = True,
           shadows: bool | None = None) -> RenderOutput:
    """Render one view. ``cam2world`` is the OpenCV camera-to-world 4x4 in the world frame."""
    shadows = scene.shadows if shadows is None else shadows
    c2w = np.asarray(cam2world, dtype=np.float64)
    w2c = np.linalg.inv(c2w)
    boxes = [_screen_box(p.aabb, w2c, intr) for p in scene.primitives]
    H, W = intr.height, intr.width
    pix_angle = 1.0 / intr.fx

    def shoot(px, py):
        o, d, zf = camera_rays(c2w, intr, px, py)

        def cull(i):
            bx = boxes[i]
            if bx is None:
                return np.zeros(len(px), bool)
            return (px >= bx[0]) & (px <= bx[1]) & (py >= bx[2]) & (py <= bx[3])

        t, ids = trace(scene, o, d, cull)
        return o, d, zf, t, ids

    yy, xx = np.mgrid[0:H, 0:W]
    px, py = xx.reshape(-1) + 0.5, yy.reshape(-1) + 0.5
    o, d, zf, t, ids = shoot(px, py)
    rgb = _shade(scene, o, d, t, ids, pix_angle, shadows)
    depth = np.where(np.isfinite(t), t * zf, np.inf).astype(np.float32).reshape(H, W)
    ids_img = ids.reshape(H, W)
    alpha = (ids != SKY).astype(np.float32)
    if antialias:
        edge = np.nonzero(_edges(ids_img, depth).reshape(-1))[0]
        if len(edge):
            k = len(EDGE_OFFSETS)
            ex = np.repeat(xx.reshape(-1)[edge], k) + np.tile(EDGE_OFFSETS[:, 0], len(edge))
            ey = np.repeat(yy.reshape(-1)[edge], k) + np.tile(EDGE_OFFSETS[:, 1], len(edge))
            eo, ed, _, et, eids = shoot(ex, ey)
            extra = _shade(scene, eo, ed, et, eids, pix_angle, shadows).reshape(len(edge), k, 3)
            rgb[edge] = (rgb[edge] + extra.sum(1)) / (k + 1)
            alpha[edge] = (alpha[edge] + (eids != SKY).reshape(len(edge), k).sum(1)) / (k + 1)
    return RenderOutput(np.clip(rgb.reshape(H, W, 3), 0, 1), depth, ids_img, alpha.reshape(H, W))
