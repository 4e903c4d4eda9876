"""The per-view visibility test of :class:`.coverage.ViewCoverage` for every view in one pass:
the same arithmetic as the NumPy reference (``ViewCoverage.visible_reference``), in float64,
compiled, over the views in parallel. A mission tests every candidate's pixels against every
training view; NumPy spent about 3 ms a view there (docs/experiments/quality-map-speed.md)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["PackedViews", "seen_in_views", "accumulate_references"]


@njit(cache=True, parallel=True)
def _seen(points, distance, origin, rot, centre, k, dist, size, depths, depth_tol, max_ratio, cos_max,
          seen, u_out, v_out):
    n_views, n_pts = seen.shape
    for i in prange(n_views):
        fx, fy, cx, cy = k[i, 0], k[i, 1], k[i, 2], k[i, 3]
        k1, k2, p1, p2 = dist[i, 0], dist[i, 1], dist[i, 2], dist[i, 3]
        w, h = size[i, 0], size[i, 1]
        for p in range(n_pts):
            dx = points[p, 0] - centre[i, 0]
            dy = points[p, 1] - centre[i, 1]
            dz = points[p, 2] - centre[i, 2]
            xc = dx * rot[i, 0, 0] + dy * rot[i, 1, 0] + dz * rot[i, 2, 0]
            yc = dx * rot[i, 0, 1] + dy * rot[i, 1, 1] + dz * rot[i, 2, 1]
            zc = dx * rot[i, 0, 2] + dy * rot[i, 1, 2] + dz * rot[i, 2, 2]
            zs = zc if zc > 1e-6 else 1e-6
            x, y = xc / zs, yc / zs
            r2 = x * x + y * y
            radial = 1.0 + k1 * r2 + k2 * r2 * r2
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            u = fx * xd + cx
            v = fy * yd + cy
            u_out[i, p] = u
            v_out[i, p] = v
            r = np.sqrt(xc * xc + yc * yc + zc * zc)
            ok = zc > 1e-3 and u >= 0 and u < w and v >= 0 and v < h
            if ok:
                ok = abs(depths[i, int(v), int(u)] - r) <= depth_tol * r and r <= max_ratio * distance[p]
            if ok and cos_max > -2.0:  # the view's ray to the point against the candidate's
                ox, oy, oz = points[p, 0] - origin[0], points[p, 1] - origin[1], points[p, 2] - origin[2]
                on = max(np.sqrt(ox * ox + oy * oy + oz * oz), 1e-12)
                ok = (ox * dx + oy * dy + oz * dz) / on >= cos_max * r
            seen[i, p] = ok


class PackedViews:
    """Views packed for :func:`seen_in_views`: rotations, centres, intrinsics, distortion,
    sizes and the depth maps in one padded array (built once per set of views)."""

    def __init__(self, cams, intrinsics, depths):
        nv = len(cams)
        c = np.asarray(cams, np.float64).reshape(nv, 4, 4)
        self.rot = np.ascontiguousarray(c[:, :3, :3])
        self.centre = np.ascontiguousarray(c[:, :3, 3])
        hmax = max((d.shape[0] for d in depths), default=1)
        wmax = max((d.shape[1] for d in depths), default=1)
        self.depths = np.zeros((nv, hmax, wmax))
        for i, d in enumerate(depths):
            self.depths[i, : d.shape[0], : d.shape[1]] = d
        self.k = np.array([[q.fx, q.fy, q.cx, q.cy] for q in intrinsics], np.float64).reshape(nv, 4)
        self.dist = np.array([q.distortion if q.distortion is not None else (0.0,) * 4 for q in intrinsics],
                             np.float64).reshape(nv, 4)
        self.size = np.array([[q.width, q.height] for q in intrinsics], np.int64).reshape(nv, 2)


def seen_in_views(points: np.ndarray, distance: np.ndarray, origin, views: PackedViews, depth_tol: float,
                  max_ratio: float, cos_max: float | None):
    """Which of the world ``points`` (P, 3) each of ``views`` sees, and where they land in it:
    (V, P) bool and pixel coordinates u, v (V, P). ``distance`` (P,): the candidate's distance
    to each point; ``origin``: its centre; ``cos_max`` None: from any direction."""
    pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    nv, n = len(views.k), len(pts)
    org = np.zeros(3) if origin is None else np.asarray(origin, np.float64).reshape(3)
    seen = np.empty((nv, n), np.bool_)
    u, v = np.empty((nv, n)), np.empty((nv, n))
    _seen(pts, np.ascontiguousarray(distance, np.float64).reshape(-1), org, views.rot, views.centre, views.k,
          views.dist, views.size, views.depths, float(depth_tol), float(max_ratio),
          -3.0 if cos_max is None else float(cos_max), seen, u, v)
    return seen, u, v


@njit(cache=True)
def _bilinear_at(img, w, h, u, v, out):
    x = min(max(u - 0.5, 0.0), w - 1.0)
    y = min(max(v - 0.5, 0.0), h - 1.0)
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    for c in range(3):
        top = img[y0, x0, c] * (1 - fx) + img[y0, x1, c] * fx
        bottom = img[y1, x0, c] * (1 - fx) + img[y1, x1, c] * fx
        out[c] = top * (1 - fy) + bottom * fy


@njit(cache=True)
def accumulate_references(seen, u, v, images, size, rgb, match_exposure, min_shared, n, err, s1, s2):
    """Each reference's colours at the pixels it sees (bilinear, its exposure matched to the
    render's by the per-channel median ratio, clipped to [0.5, 2], when it shares at least
    ``min_shared`` pixels), summed into the per-pixel count ``n``, absolute error ``err``
    and colour sums ``s1``, ``s2``. ``images`` (V, H, W, 3), each padded from its ``size``
    (width, height)."""
    n_views, n_pts = seen.shape
    idx = np.empty(n_pts, np.int64)
    col = np.empty((n_pts, 3))
    ratio = np.empty(n_pts)
    gain = np.ones(3)
    for i in range(n_views):
        m = 0
        for p in range(n_pts):
            if seen[i, p]:
                idx[m] = p
                _bilinear_at(images[i], size[i, 0], size[i, 1], u[i, p], v[i, p], col[m])
                m += 1
        if m == 0:
            continue
        gain[:] = 1.0
        if match_exposure and m >= min_shared:
            found = True
            for c in range(3):
                k = 0
                for j in range(m):
                    if col[j, c] > 0.02:
                        ratio[k] = rgb[idx[j], c] / col[j, c]
                        k += 1
                if k == 0:
                    found = False
                    break
                gain[c] = min(max(np.median(ratio[:k]), 0.5), 2.0)
            if not found:
                gain[:] = 1.0
        for j in range(m):
            p = idx[j]
            n[p] += 1
            e = 0.0
            for c in range(3):
                x = col[j, c] * gain[c]
                e += abs(x - rgb[p, c])
                s1[p, c] += x
                s2[p, c] += x * x
            err[p] += e / 3.0
