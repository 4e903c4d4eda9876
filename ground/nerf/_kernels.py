"""CPU kernels (numba) for the grid engine's hot loops: ray marching with occupancy,
trilinear grid lookup and its gradient, and Adam over touched rows.

One routine steps a ray through its samples (:func:`_next_sample`, its parameters one
:class:`March`); the march, rendering and training's fused forward all go through it, and all
stop a ray where :func:`_opaque` says.

Each has a torch reference (:mod:`.sampler`, :mod:`.grid`, :mod:`.optim`) that runs on any
device and that tests hold these to. Vertex layout, corner order and contraction are the
same as there: row = (ix * R + iy) * R + iz, vertices spanning [-bound, bound].
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, prange

__all__ = ["March", "Rays", "Shading", "Slots", "march", "grid_forward", "grid_density", "grid_backward", "adam_rows", "render_rays",
           "train_forward", "train_backward", "grid_backward_slots"]


@njit(cache=True, inline="always")
def _contract(x, y, z, a):
    """L-inf contraction with the unit cube scaled to ``[-a, a]`` (see :func:`.field.contract`)."""
    n = max(abs(x), abs(y), abs(z))
    if n <= 1.0:
        return x * a, y * a, z * a
    s = (2.0 - (2.0 - a) / n) / n
    return x * s, y * s, z * s


@njit(cache=True, inline="always")
def _occ_cell(v, cells, bound):
    """The occupancy cell index of grid coordinate ``v`` along one axis (clamped)."""
    return min(max(int(np.floor((v + bound) * (cells / (2.0 * bound)))), 0), cells - 1)


@njit(cache=True, inline="always")
def _occupied(x, y, z, occ, cells, bound):
    i, j, k = _occ_cell(x, cells, bound), _occ_cell(y, cells, bound), _occ_cell(z, cells, bound)
    return occ[(i * cells + j) * cells + k]


@njit(cache=True, inline="always")
def _outer(te, m, n_outer, far):
    """Midpoint and length of the m-th outer segment: evenly spaced in s, t = te / (1 - s)."""
    s0 = m / n_outer * (1.0 - te / far)
    s1 = (m + 1) / n_outer * (1.0 - te / far)
    e0, e1 = te / (1.0 - s0), te / (1.0 - s1)
    return 0.5 * (e0 + e1), e1 - e0


@njit(cache=True, inline="always")
def _grid_point(o, d, r, t, inv_ext, contracted):
    """Grid coordinates of the normalised point ``o[r] + t d[r]``. ``contracted``: 0 for a
    bounded scene, else the grid coordinate of the box of interest's faces (its inner scale,
    :attr:`..model.SceneNorm.inner_scale`)."""
    x = (o[r, 0] + d[r, 0] * t) * inv_ext[0]
    y = (o[r, 1] + d[r, 1] * t) * inv_ext[1]
    z = (o[r, 2] + d[r, 2] * t) * inv_ext[2]
    if contracted > 0.0:
        return _contract(x, y, z, contracted)
    return x, y, z


@njit(cache=True, inline="always")
def _inner_scale(contracted):
    """Grid units per unit of box coordinates inside the box: ``contracted``'s scale, or 1."""
    return contracted if contracted > 0.0 else 1.0


@njit(cache=True, inline="always")
def _above_sky(o, d, r, t, inv_ext, sky):
    """Whether the point at ``t`` on ray ``r`` is open sky, left to the environment map: above
    ``sky[0]`` (grid z before contraction; the box top is 1), or on a ray rising at least
    ``sky[1]`` (its direction's z), or on a descending ray that meets the ground plane (normalised
    z ``sky[2]``) farther than ``sky[3]`` from the centre, horizontally. Only asked of samples
    beyond the box."""
    if (o[r, 2] + d[r, 2] * t) * inv_ext[2] > sky[0] or d[r, 2] >= sky[1]:
        return True
    if d[r, 2] >= 0.0:
        return False
    tg = (sky[2] - o[r, 2]) / d[r, 2]
    gx, gy = o[r, 0] + d[r, 0] * tg, o[r, 1] + d[r, 1] * tg
    return tg > 0.0 and gx * gx + gy * gy > sky[3] * sky[3]


@njit(cache=True, inline="always")
def _outer_start(o, r, t0, t1, near):
    """Where a ray's outer samples begin: its box exit, or for a ray that misses the box the
    camera's own distance from the centre."""
    return max(t1[r] if t1[r] > t0[r] else np.sqrt(o[r, 0] ** 2 + o[r, 1] ** 2 + o[r, 2] ** 2), near)


March = namedtuple("March", "step occ cells bound contracted n_outer far sky near inv_ext coarse coarse_cells block")
March.__doc__ = """How rays are sampled, one structure for every kernel that marches: the inner step (normalised
units), the occupancy (flat, ``cells``^3 over ``[-bound, bound]``), ``contracted`` (0 for a bounded
scene, else the inner scale, :func:`_grid_point`), the outer samples' number and far distance, the
open sky (:func:`_above_sky`), the near distance, 1 / the box's extent per axis, and the occupancy
max-pooled into ``block``^3-cell blocks (``coarse``, ``coarse_cells``^3) whose empty runs are jumped.
Built by :func:`.sampler.march_params`."""

Rays = namedtuple("Rays", "o d t0 t1 u")
Rays.__doc__ = """Normalised rays (origins, unit directions), their box entry and exit, and where in its step each
ray's inner samples lie (``u``: the training jitter, 0.5 for rendering)."""

Shading = namedtuple("Shading", "res dens col n_sh shift")
Shading.__doc__ = """The field a march reads: the vertex grid's side, its density and SH colour tables, the SH
coefficients per channel and the density's shift before the softplus."""

Slots = namedtuple("Slots", "xg sigma delta col trans dsp t")
Slots.__doc__ = """What :func:`train_forward` keeps of each sample for :func:`train_backward` (ray ``r``'s in slots
``r * cap ..``): grid point, density, segment length, colour, transmittance in front, the softplus
slope and the distance along the ray (-1 beyond the box)."""


_JUMP_MARGIN = 1e-3
"""How close to an empty block's far face, in steps, a sample may lie and still be stepped, not
jumped: a sample on the face itself (up to rounding) may belong to the next block. (The jump
once stopped a whole sample short, which cost every block crossed one more step: a quarter of
a render's steps on the totem, docs/experiments/nerf-headroom.md.)"""


@njit(cache=True, inline="always")
def _ray_span(r, rays, mp):
    """Ray ``r``'s inner sample count, where its outer samples start and its sample count in all."""
    n_inner = 0
    if rays.t1[r] > rays.t0[r]:
        n_inner = int(np.ceil((rays.t1[r] - rays.t0[r]) / mp.step))
    total = n_inner + (mp.n_outer if mp.contracted > 0.0 else 0)
    return n_inner, _outer_start(rays.o, r, rays.t0, rays.t1, mp.near), total


@njit(cache=True, inline="always")
def _next_sample(r, k, n_inner, te, total, rays, mp):
    """Ray ``r``'s first occupied sample after index ``k``: ``(k, t, segment, x, y, z)`` with its
    grid point, or ``k == total`` when none is left. The one sample-stepping routine: the
    march, rendering and training all step through it.

    Inner samples lie at ``t0 + (k + u) step``. A run of them in an empty block (``coarse``) is
    jumped to the first sample past the block's far face (:data:`_JUMP_MARGIN`) and never past
    the last inner sample: every jumped sample lies in that block and would have failed the
    occupancy test, so the samples found are the same as stepping them all. Outer samples
    (contracted scenes) are evenly spaced in disparity beyond the box, none in open sky."""
    o, d, t0, t1 = rays.o, rays.d, rays.t0, rays.t1
    bound, cells = mp.bound, mp.cells
    while k + 1 < total:
        k += 1
        if k < n_inner:
            t = t0[r] + (k + rays.u[r]) * mp.step
            if t >= t1[r]:
                k = n_inner - 1
                continue
            x, y, z = _grid_point(o, d, r, t, mp.inv_ext, mp.contracted)
            ci, cj, ck = _occ_cell(x, cells, bound), _occ_cell(y, cells, bound), _occ_cell(z, cells, bound)
            inv_b = 1.0 / mp.block  # (ci + 0.5) / block, floored: ci // block without three integer divisions
            bi, bj, bk = int((ci + 0.5) * inv_b), int((cj + 0.5) * inv_b), int((ck + 0.5) * inv_b)
            cc = mp.coarse_cells
            if not mp.coarse[(bi * cc + bj) * cc + bk]:
                a_in = _inner_scale(mp.contracted)
                block_g = mp.block * 2.0 * bound / cells
                t_out = 1e30
                for g, dg, b in ((x, d[r, 0] * mp.inv_ext[0] * a_in, bi), (y, d[r, 1] * mp.inv_ext[1] * a_in, bj),
                                 (z, d[r, 2] * mp.inv_ext[2] * a_in, bk)):
                    if abs(dg) > 1e-12:
                        t_out = min(t_out, ((b + (1.0 if dg > 0 else 0.0)) * block_g - bound - g) / dg)
                k_next = min(int(np.floor((t + t_out - t0[r]) / mp.step - rays.u[r] - _JUMP_MARGIN)), n_inner - 1)
                if k_next > k:
                    k = k_next
                continue
            if mp.occ[(ci * cells + cj) * cells + ck]:
                return k, t, mp.step, x, y, z
        else:
            t, seg = _outer(te, k - n_inner, mp.n_outer, mp.far)
            if _above_sky(o, d, r, t, mp.inv_ext, mp.sky):
                continue
            x, y, z = _grid_point(o, d, r, t, mp.inv_ext, mp.contracted)
            if _occupied(x, y, z, mp.occ, cells, bound):
                return k, t, seg, x, y, z
    return total, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def _opaque(trans, min_trans):
    """Whether a ray stops: its transmittance down to ``min_trans``. The samples kept are those
    with more than ``min_trans`` in front of them, as the torch path's keeps them
    (``trans > min_transmittance``), in training and in rendering alike."""
    return trans <= min_trans


@njit(cache=True)
def _march_ray(r, rays, mp, p, rid, ts, deltas, xg, write):
    """Visit ray ``r``'s occupied samples, writing them from index ``p`` when ``write``;
    returns the index after the last one (so a first pass counts, a second fills)."""
    n_inner, te, total = _ray_span(r, rays, mp)
    k = -1
    while True:
        k, t, seg, x, y, z = _next_sample(r, k, n_inner, te, total, rays, mp)
        if k >= total:
            return p
        if write:
            rid[p], ts[p], deltas[p] = r, t, seg
            xg[p, 0], xg[p, 1], xg[p, 2] = x, y, z
        p += 1


@njit(cache=True, parallel=True)
def march(rays, mp):
    """Occupied samples along each ray: (ray_id, t, delta, xg) flat, grouped by ray."""
    n = rays.o.shape[0]
    counts = np.zeros(n, np.int64)
    no_i, no_f, no_x = np.empty(0, np.int64), np.empty(0, np.float32), np.empty((0, 3), np.float32)
    for r in prange(n):
        counts[r] = _march_ray(r, rays, mp, 0, no_i, no_f, no_f, no_x, False)
    offsets = np.zeros(n + 1, np.int64)
    for r in range(n):
        offsets[r + 1] = offsets[r] + counts[r]
    total = offsets[n]
    rid = np.empty(total, np.int64)
    ts = np.empty(total, np.float32)
    deltas = np.empty(total, np.float32)
    xg = np.empty((total, 3), np.float32)
    for r in prange(n):
        _march_ray(r, rays, mp, offsets[r], rid, ts, deltas, xg, True)
    return rid, ts, deltas, xg


@njit(cache=True, inline="always")
def _cell(v, res, bound):
    u = (v + bound) * ((res - 1) / (2.0 * bound))
    u = min(max(u, 0.0), res - 1.0)
    i = min(int(np.floor(u)), res - 2)
    return i, u - i


@njit(cache=True, inline="always")
def _density_at(x, y, z, res, bound, dens):
    ix, fx = _cell(x, res, bound)
    iy, fy = _cell(y, res, bound)
    iz, fz = _cell(z, res, bound)
    acc = 0.0
    for a in range(2):
        wa = fx if a else 1.0 - fx
        for b in range(2):
            wb = fy if b else 1.0 - fy
            for e in range(2):
                acc += wa * wb * (fz if e else 1.0 - fz) * dens[((ix + a) * res + iy + b) * res + iz + e, 0]
    return acc


@njit(cache=True, parallel=True)
def grid_forward(xg, res, bound, dens, col, out_d, out_c):
    """Trilinear density (P,) and colour (P, C) at grid points xg (P, 3)."""
    nc = col.shape[1]
    for p in prange(xg.shape[0]):
        ix, fx = _cell(xg[p, 0], res, bound)
        iy, fy = _cell(xg[p, 1], res, bound)
        iz, fz = _cell(xg[p, 2], res, bound)
        acc_d = 0.0
        for c in range(nc):
            out_c[p, c] = 0.0
        for a in range(2):
            wa = fx if a else 1.0 - fx
            for b in range(2):
                wb = fy if b else 1.0 - fy
                for e in range(2):
                    w = wa * wb * (fz if e else 1.0 - fz)
                    row = ((ix + a) * res + iy + b) * res + iz + e
                    acc_d += w * dens[row, 0]
                    for c in range(nc):
                        out_c[p, c] += w * col[row, c]
        out_d[p] = acc_d


@njit(cache=True, parallel=True)
def grid_position_grad(xg, res, bound, dens, col, g_d, g_c, out):
    """The gradient (P, 3) of the lookups of :func:`grid_forward` with respect to the points
    ``xg``, given theirs (``g_d`` (P,), ``g_c`` (P, C)): what a refined camera learns through
    (none along an axis where the point lies beyond the grid's edge, as its clamp has none)."""
    nc = col.shape[1]
    s = (res - 1) / (2.0 * bound)
    for p in prange(xg.shape[0]):
        ix, fx = _cell(xg[p, 0], res, bound)
        iy, fy = _cell(xg[p, 1], res, bound)
        iz, fz = _cell(xg[p, 2], res, bound)
        gx, gy, gz = 0.0, 0.0, 0.0
        for a in range(2):
            wa, da = (fx, 1.0) if a else (1.0 - fx, -1.0)
            for b in range(2):
                wb, db = (fy, 1.0) if b else (1.0 - fy, -1.0)
                for e in range(2):
                    we, de = (fz, 1.0) if e else (1.0 - fz, -1.0)
                    row = ((ix + a) * res + iy + b) * res + iz + e
                    v = g_d[p] * dens[row, 0]
                    for c in range(nc):
                        v += g_c[p, c] * col[row, c]
                    gx += da * wb * we * v
                    gy += wa * db * we * v
                    gz += wa * wb * de * v
        for k, g in ((0, gx), (1, gy), (2, gz)):
            u = (xg[p, k] + bound) * s
            out[p, k] = g * s if 0.0 < u < res - 1.0 else 0.0


@njit(cache=True, parallel=True)
def grid_density(xg, res, bound, dens, out_d):
    for p in prange(xg.shape[0]):
        out_d[p] = _density_at(xg[p, 0], xg[p, 1], xg[p, 2], res, bound, dens)


@njit(cache=True, inline="always")
def _scatter(xg, p, res, bound, g_d, g_c, buf_d, buf_c, flag, lo, hi):
    """Add sample ``p``'s gradient to its 8 corner rows, trilinearly weighted; flag them.
    Only the corners in x-slabs ``lo <= ix < hi`` (all of them: 0, res)."""
    nc = buf_c.shape[1]
    ix, fx = _cell(xg[p, 0], res, bound)
    if ix + 1 < lo or ix >= hi:
        return
    iy, fy = _cell(xg[p, 1], res, bound)
    iz, fz = _cell(xg[p, 2], res, bound)
    for a in range(2):
        if ix + a < lo or ix + a >= hi:
            continue
        wa = fx if a else 1.0 - fx
        for b in range(2):
            wb = fy if b else 1.0 - fy
            for e in range(2):
                w = wa * wb * (fz if e else 1.0 - fz)
                row = ((ix + a) * res + iy + b) * res + iz + e
                flag[row] = True
                buf_d[row, 0] += w * g_d[p]
                for c in range(nc):
                    buf_c[row, c] += w * g_c[p, c]


@njit(cache=True)
def grid_backward(xg, res, bound, g_d, g_c, buf_d, buf_c, flag):
    """Accumulate the gradient of the lookups into dense buffers; flag the rows touched."""
    for p in range(xg.shape[0]):
        _scatter(xg, p, res, bound, g_d, g_c, buf_d, buf_c, flag, 0, res)


@njit(cache=True, inline="always")
def _adam_row(param, buf, m, v, r, lr, b1, b2, eps, c1, c2, res, tv):
    nc = param.shape[1]
    rr = res * res
    ix, iy, iz = r // rr, (r // res) % res, r % res
    for c in range(nc):
        g = buf[r, c]
        smooth = 0.0
        if tv > 0:
            p0 = param[r, c]
            acc = 0.0
            if ix > 0:
                acc += p0 - param[r - rr, c]
            if ix < res - 1:
                acc += p0 - param[r + rr, c]
            if iy > 0:
                acc += p0 - param[r - res, c]
            if iy < res - 1:
                acc += p0 - param[r + res, c]
            if iz > 0:
                acc += p0 - param[r - 1, c]
            if iz < res - 1:
                acc += p0 - param[r + 1, c]
            smooth = tv * acc
        mm = b1 * m[r, c] + (1 - b1) * g
        vv = b2 * v[r, c] + (1 - b2) * g * g
        m[r, c] = mm
        v[r, c] = vv
        param[r, c] -= lr * (mm / c1) / (np.sqrt(vv / c2) + eps) + smooth
        buf[r, c] = 0.0


ADAM_CHUNKS = 16


@njit(cache=True)
def adam_chunk_starts(rows, res, n_chunks):
    """Where each of the sweep's chunks starts in ``rows`` (and where the last ends).

    A chunk is a run of whole x-slabs of the grid (never empty as a slab range, whether or not
    it holds rows), cut near equal shares of the rows. A row's x-neighbours lie in its own slab's
    neighbours, so they are in its own chunk or the next one over, never two chunks away."""
    n = rows.shape[0]
    k_n = min(n_chunks, res)
    rr = res * res
    slab = np.empty(k_n + 1, np.int64)
    slab[0] = 0
    slab[k_n] = res
    for k in range(1, k_n):
        q = rows[min(n - 1, k * n // k_n)] // rr if n > 0 else 0
        slab[k] = min(max(q, slab[k - 1] + 1), res - (k_n - k))
    return np.searchsorted(rows, slab * rr)


@njit(cache=True, parallel=True)
def adam_rows(param, buf, m, v, rows, flag, lr, b1, b2, eps, c1, c2, clear_flag, res, tv):
    """Adam on the given ``rows`` of ``param`` (the flagged ones: ``np.flatnonzero(flag)``,
    found once for both tables); clears their buffer (and their flag if asked).

    ``tv`` > 0 then takes a plain gradient step of size ``tv`` on ``1/2 sum (p_r - p_nb)^2`` over
    each touched row's six grid neighbours: a diffusion step (stable for tv < 1/6), the grid
    engine's smoothness prior. It is kept out of Adam, whose step size ignores a gradient's scale.

    The rows are stepped in place, a Gauss-Seidel sweep: a row reads its neighbours as they are,
    those before it in the sweep already stepped. The sorted rows are cut into
    :data:`ADAM_CHUNKS` chunks of whole x-slabs (:func:`adam_chunk_starts`); the even chunks are
    swept in parallel, then the odd ones, each chunk in order by one thread. No thread reads a
    row another thread is writing, so a training repeats bit for bit whatever the threads'
    timing and their number. (Stepping all rows in parallel, in place, let a row read a
    neighbour that another thread had or had not yet stepped: on a 2-core CI machine two
    trainings of the same seed and steps disagreed. A separate diffusion pass from the table as
    it was (Jacobi) trained tower_yard's flight I 35-40 % slower to the same held-out PSNR.)"""
    starts = adam_chunk_starts(rows, res, ADAM_CHUNKS)
    n_chunks = starts.shape[0] - 1
    for parity in range(2):
        for h in prange((n_chunks + 1 - parity) // 2):
            k = 2 * h + parity
            for j in range(starts[k], starts[k + 1]):
                _adam_row(param, buf, m, v, rows[j], lr, b1, b2, eps, c1, c2, res, tv)
                if clear_flag:
                    flag[rows[j]] = False
    return rows.shape[0]


@njit(cache=True, inline="always")
def _shade_sample(x, y, z, res, bound, col, basis_r, n_sh, out):
    ix, fx = _cell(x, res, bound)
    iy, fy = _cell(y, res, bound)
    iz, fz = _cell(z, res, bound)
    for c in range(3):
        out[c] = 0.0
    for a in range(2):
        wa = fx if a else 1.0 - fx
        for b in range(2):
            wb = fy if b else 1.0 - fy
            for e in range(2):
                w = wa * wb * (fz if e else 1.0 - fz)
                row = ((ix + a) * res + iy + b) * res + iz + e
                for c in range(3):
                    s = 0.0
                    for k in range(n_sh):
                        s += col[row, c * n_sh + k] * basis_r[k]
                    out[c] += w * s
    for c in range(3):
        out[c] = 1.0 / (1.0 + np.exp(-out[c]))


@njit(cache=True, inline="always")
def _softplus(v):
    return v + np.log1p(np.exp(-v)) if v > 0 else np.log1p(np.exp(v))


@njit(cache=True, parallel=True)
def render_rays(rays, mp, sh, basis, min_trans, out_rgb, out_depth, out_acc):
    """Inference: march, shade and composite each ray in one pass (:func:`_next_sample`),
    stopping once it is opaque (:func:`_opaque`); the same samples and formulas as training."""
    n = rays.o.shape[0]
    for r in prange(n):
        trans = 1.0
        rgb = np.zeros(3)
        tmp = np.zeros(3)
        depth = 0.0
        n_inner, te, total = _ray_span(r, rays, mp)
        k = -1
        while True:
            k, t, seg, x, y, z = _next_sample(r, k, n_inner, te, total, rays, mp)
            if k >= total:
                break
            sigma = _softplus(_density_at(x, y, z, sh.res, mp.bound, sh.dens) + sh.shift)
            alpha = 1.0 - np.exp(-sigma * seg)
            if alpha <= 0.0:
                continue
            w = trans * alpha
            _shade_sample(x, y, z, sh.res, mp.bound, sh.col, basis[r], sh.n_sh, tmp)
            for c in range(3):
                rgb[c] += w * tmp[c]
            depth += w * t
            trans *= 1.0 - alpha
            if _opaque(trans, min_trans):
                break
        for c in range(3):
            out_rgb[r, c] = rgb[c]
        out_depth[r] = depth
        out_acc[r] = 1.0 - trans


# -- training: march, shade and composite each ray in one pass, and its exact backward


@njit(cache=True, parallel=True)
def train_forward(rays, mp, sh, basis, min_trans, cap, out_rgb, out_acc, out_depth, out_dist, counts, slots):
    """The training forward of :meth:`NerfModel.forward` fused per ray: the same jittered
    samples (:func:`_next_sample`), the same stop (:func:`_opaque`, the samples the
    density-only pass would drop), foreground colour, opacity and depth.

    Ray ``r``'s samples are kept for the backward in ``slots`` ``r * cap ..`` (``counts[r]`` of
    them, :class:`Slots`). ``out_dist``: each ray's distortion over its samples inside the box
    (see :func:`.volume.distortion`)."""
    # (unpacked here: numba 0.68 loses a prange body's writes to an array reached through a tuple)
    s_xg, s_sigma, s_delta, s_col, s_trans, s_dsp, s_t = slots
    n = rays.o.shape[0]
    for r in prange(n):
        base = r * cap
        m = 0
        trans = 1.0
        cr, cg, cb, depth = 0.0, 0.0, 0.0, 0.0
        dist, w_lt, s_lt = 0.0, 0.0, 0.0  # distortion and the inner weights' running sums
        n_inner, te, total = _ray_span(r, rays, mp)
        tmp = np.zeros(3)
        k = -1
        while True:
            k, t, seg, x, y, z = _next_sample(r, k, n_inner, te, total, rays, mp)
            if k >= total or m == cap:  # (m == cap cannot happen: cap >= the ray's sample count; kept as a bound)
                break
            raw = _density_at(x, y, z, sh.res, mp.bound, sh.dens) + sh.shift
            sigma = _softplus(raw)
            alpha = 1.0 - np.exp(-sigma * seg)
            _shade_sample(x, y, z, sh.res, mp.bound, sh.col, basis[r], sh.n_sh, tmp)
            w = trans * alpha
            p = base + m
            s_xg[p, 0], s_xg[p, 1], s_xg[p, 2] = x, y, z
            s_sigma[p], s_delta[p], s_trans[p] = sigma, seg, trans
            s_dsp[p] = 1.0 / (1.0 + np.exp(-raw))
            s_col[p, 0], s_col[p, 1], s_col[p, 2] = tmp[0], tmp[1], tmp[2]
            s_t[p] = t if k < n_inner else -1.0
            if k < n_inner:  # distortion: sum_i w_i (2 (t_i W_<i - S_<i) + w_i delta_i / 3), inner samples
                dist += w * (2.0 * (t * w_lt - s_lt) + w * seg / 3.0)
                w_lt += w
                s_lt += w * t
            m += 1
            cr += w * tmp[0]
            cg += w * tmp[1]
            cb += w * tmp[2]
            depth += w * t
            trans *= 1.0 - alpha
            if _opaque(trans, min_trans):
                break
        counts[r] = m
        out_rgb[r, 0], out_rgb[r, 1], out_rgb[r, 2] = cr, cg, cb
        out_acc[r] = 1.0 - trans
        out_depth[r] = depth
        out_dist[r] = dist


@njit(cache=True, inline="always")
def _dist_dw(t, w, delta, w_lt, s_lt, w_tot, s_tot):
    """d distortion / d w_i for an inner sample at ``t`` of weight ``w``, from the sums of the
    inner weights (and weight x distance) in front of it and over the whole ray:
    2 sum_j w_j |t - t_j| + 2 w delta / 3."""
    return 2.0 * (t * w_lt - s_lt + (s_tot - s_lt - w * t) - t * (w_tot - w_lt - w)) + 2.0 * w * delta / 3.0


@njit(cache=True, parallel=True)
def train_backward(counts, cap, g_rgb, g_acc, g_dist, out_rgb, out_acc, basis, n_sh, slots, g_raw_d, g_raw_c):
    """Per-sample gradients of the raw density and SH coefficients from the per-ray ones.

    With tau_i = sigma_i delta_i, w_i = T_i alpha_i, C = sum_i w_i c_i and acc = 1 - T_end:
    dw_i/dtau_i = T_{i+1}, dw_j/dtau_i = -w_j for j > i; so dC/dtau_i = T_{i+1} c_i - (C - C_{<=i}),
    dacc/dtau_i = T_end, dC/dc_i = w_i; and for the distortion D, whose dD/dw_i = g_i =
    2 sum_j w_j |t_i - t_j| + 2 w_i delta_i / 3 (inner samples), dD/dtau_i = g_i T_{i+1} - sum_{j>i} g_j w_j."""
    _, s_sigma, s_delta, s_col, s_trans, s_dsp, s_t = slots
    n = counts.shape[0]
    for r in prange(n):
        base = r * cap
        t_end = 1.0 - out_acc[r]
        c_le0, c_le1, c_le2 = 0.0, 0.0, 0.0
        g0, g1, g2 = g_rgb[r, 0], g_rgb[r, 1], g_rgb[r, 2]
        gd = g_dist[r]
        w_tot, s_tot, gw_tot = 0.0, 0.0, 0.0
        if gd != 0.0:  # totals of the inner weights, then of g_j w_j
            for i in range(counts[r]):
                p = base + i
                if s_t[p] >= 0.0:
                    w = s_trans[p] * (1.0 - np.exp(-s_sigma[p] * s_delta[p]))
                    w_tot += w
                    s_tot += w * s_t[p]
            w_lt, s_lt = 0.0, 0.0
            for i in range(counts[r]):
                p = base + i
                if s_t[p] >= 0.0:
                    w = s_trans[p] * (1.0 - np.exp(-s_sigma[p] * s_delta[p]))
                    tp = s_t[p]
                    g = _dist_dw(tp, w, s_delta[p], w_lt, s_lt, w_tot, s_tot)
                    gw_tot += g * w
                    w_lt += w
                    s_lt += w * tp
        w_lt, s_lt, gw_le = 0.0, 0.0, 0.0
        for i in range(counts[r]):
            p = base + i
            alpha = 1.0 - np.exp(-s_sigma[p] * s_delta[p])
            w = s_trans[p] * alpha
            t_next = s_trans[p] * (1.0 - alpha)
            c0, c1, c2 = s_col[p, 0], s_col[p, 1], s_col[p, 2]
            c_le0 += w * c0
            c_le1 += w * c1
            c_le2 += w * c2
            d_tau = (g0 * (t_next * c0 - (out_rgb[r, 0] - c_le0)) + g1 * (t_next * c1 - (out_rgb[r, 1] - c_le1))
                     + g2 * (t_next * c2 - (out_rgb[r, 2] - c_le2)) + g_acc[r] * t_end)
            if gd != 0.0:
                g = 0.0
                if s_t[p] >= 0.0:
                    tp = s_t[p]
                    g = _dist_dw(tp, w, s_delta[p], w_lt, s_lt, w_tot, s_tot)
                    w_lt += w
                    s_lt += w * tp
                gw_le += g * w
                d_tau += gd * (g * t_next - (gw_tot - gw_le))
            g_raw_d[p] = d_tau * s_delta[p] * s_dsp[p]
            gs0 = g0 * w * c0 * (1.0 - c0)
            gs1 = g1 * w * c1 * (1.0 - c1)
            gs2 = g2 * w * c2 * (1.0 - c2)
            for k in range(n_sh):
                b = basis[r, k]
                g_raw_c[p, k] = gs0 * b
                g_raw_c[p, n_sh + k] = gs1 * b
                g_raw_c[p, 2 * n_sh + k] = gs2 * b


@njit(cache=True)
def slot_slab_shares(xg, counts, cap, res, bound, n_shares):
    """Cut the grid's x-slabs into ``n_shares`` runs (``n_shares + 1`` slab bounds) of about
    equal numbers of slotted samples (counted on every 8th ray)."""
    hist = np.zeros(res, np.int64)
    for r in range(0, counts.shape[0], 8):
        for i in range(counts[r]):
            ix, _ = _cell(xg[r * cap + i, 0], res, bound)
            hist[ix] += 1
    total = hist.sum()
    bounds = np.full(n_shares + 1, res, np.int64)
    bounds[0] = 0
    k, run = 1, 0
    for sx in range(res):
        run += hist[sx]
        while k < n_shares and run * n_shares >= k * total:
            bounds[k] = sx + 1
            k += 1
    return bounds


@njit(cache=True, parallel=True)
def grid_backward_slots(xg, counts, cap, res, bound, g_d, g_c, buf_d, buf_c, flag, n_shares):
    """:func:`grid_backward` over the slotted samples of :func:`train_forward`, in parallel
    (``n_shares``: the number of threads, ``numba.get_num_threads()``).

    Each thread owns a run of the grid's x-slabs (:func:`slot_slab_shares`) and goes through
    every sample in order, adding only to the corner rows in its own slabs. A row so receives
    its additions in the samples' order, as one thread going through them all would add them:
    the sums are the same bit for bit whatever the number of threads (a scatter over samples
    shared among threads would add in the threads' order, and need atomics)."""
    bounds = slot_slab_shares(xg, counts, cap, res, bound, n_shares)
    for k in prange(n_shares):
        for r in range(counts.shape[0]):
            for i in range(counts[r]):
                _scatter(xg, r * cap + i, res, bound, g_d, g_c, buf_d, buf_c, flag, bounds[k], bounds[k + 1])
