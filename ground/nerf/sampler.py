"""Where along each ray to evaluate the field: uniform steps, empty space skipped.

Inside the unit cube of normalised coordinates the step is ``step_ratio`` of a voxel; for an
unbounded scene ``n_outer`` more samples follow the ray out to ``far``, evenly spaced in the
contracted coordinate (t = t_exit / (1 - s)). Samples that land in cells the occupancy grid
marks empty are dropped, so a ray costs only what its occupied stretch costs.

The occupancy grid has a cell between every 8 neighbouring vertices of the field; a cell is
occupied when the largest density at its corners would make a step's opacity exceed
``threshold``, and never when it is carved (known empty, see :func:`carve`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

# The numba kernels (:mod:`._kernels`, compiled on first use) are imported where the CPU backend runs.

__all__ = ["SamplerConfig", "Samples", "OccupancyGrid", "sample_rays", "ray_box", "far_ground", "step_size", "march_params"]


@dataclass(frozen=True)
class SamplerConfig:
    step_ratio: float = 2.0
    """step length in voxels (of the finest axis) of the current grid"""
    n_outer: int = 48
    """samples beyond the box of interest (unbounded scenes), evenly spaced in 1 / distance"""
    far: float = 200.0
    """how far rays go, in normalised units (unbounded scenes)"""
    near: float = 0.02
    """closest sample to the camera, normalised units"""
    threshold: float = 1e-4
    """opacity per step above which a cell counts as occupied"""
    min_transmittance: float = 1e-4
    """samples behind this little transmittance are skipped (found by a density-only pass)"""
    render_min_transmittance: float = 1e-2
    """the same when rendering (no gradient): a ray stops once 99 % opaque. Measured on a
    120 s totem model (60 held-out views, anti-aliased): 1e-4 30.602 dB at 13.7 views/s,
    1e-3 30.603 dB at 17.7, 1e-2 30.57 dB at 20.7"""
    open_sky: bool | None = None
    """unbounded scenes in a z-up frame (drone captures in local ENU): nothing but sky lies
    above the box of interest's top outside the box, so no samples are taken there and the
    environment map — a smooth function of direction — shows the sky. Without it the sky is
    painted, vertex by vertex, on the contracted grid (rays there turn opaque long before
    they reach the map), and sky directions no training view saw stay fog (measured on a
    courtyard survey flown at 8 m: near-horizontal views from 3-5 m rendered a grey-white
    noisy sky; with it, a smooth blue one). ``flynerf bench nerf --data courtyard --seconds
    180``, run side by side: 28.75 dB without, 29.06 dB with. Wrong where tall things stand
    outside the box: they become part of the sky. None: decided by the trainer's preset
    (:func:`..presets.apply_preset`), which turns it on for unbounded captures without a
    declared box whose cameras stand upright in a z-up frame."""

    sky_from_horizon: bool = True
    """with ``open_sky``, also nothing but sky beyond the box at or above the horizon: a rising
    ray takes no samples once it has left the box. The box's top alone leaves the sky near
    the horizon to the grid — a ray from 3 m climbing at a few degrees stays below a 10 m top
    for a hundred metres of contracted space — and there it was painted opaque fog (low
    near-horizontal views of the simulator's scenes: the sky was 75-88 % of the squared error
    of the worst held-out views). Wrong for things outside the box that rise above the
    camera: they are drawn by the environment map, as if infinitely far."""

    horizon_margin_deg: float = 0.0
    """with ``open_sky`` and ``sky_from_horizon``: the environment map also draws rays that
    leave the box descending by less than this many degrees. For a drone's views (the mission
    sets 3: ``MissionConfig.nerf``) they reach the ground far away (from 2 m up,
    38 m; from 10 m, 190 m), where a view's position hardly changes what it shows; painted on
    the contracted grid instead, the band under the horizon came out grey fog wherever no
    training view had stood (the simulator's scenes, whose ground ends 60 m
    out and shows the sky beyond: rendered 0.55 grey where the truth was 0.77-0.91, the bulk
    of the worst held-out views' error once the sky above was the map's). Flight I of the
    three demo missions retrained 100 s with the open sky, 160 held-out poses, 10% PSNR at
    0 / 1.5 / 3 / 4.5 / 6 degrees: courtyard 19.20 / 19.40 / 19.83 / 19.77 / 17.74 dB
    (6 degrees hands real ground to the map); tower_yard 14.47 -> 15.26 and monument
    13.50 -> 16.30 at 3. Wrong for tall things far outside the box seen below the horizon
    (a view from above them): they are drawn as if infinitely far. 0 by default: a handheld
    walk's camera, 1.5 m up, sees real ground 30-60 m out in that band (``flynerf bench nerf
    --data phone:monument --seconds 180``: 18.61 dB at 0, 18.34 at 3)."""

    far_ground_m: float = math.inf
    """with ``open_sky`` and ``sky_from_horizon``: a ray that leaves the box descending and
    would meet the ground plane (``z = ground_z_m``, world units) farther than this from the
    box's centre, horizontally, takes no samples out there: the model shows its **far ground**
    (:meth:`..model.NerfModel.background`), a learned polar texture of the ground plane added to
    the environment map's colour for that direction. What a view sees of distant ground then
    follows from where its rays land — from 2 m up the ground 40 m out is 2.9 degrees under the
    horizon, from 10 m 14 degrees — where ``horizon_margin_deg`` gives every camera one angle
    and the contracted grid paints that ground on a few coarse cells that only the views which
    stood near them teach. Flight I of the three demo missions retrained with the open sky
    (1000 steps, the demos' 160 held-out poses), held-out 10% PSNR / mean, off -> 40 m:
    courtyard s0 19.62 / 23.08 -> 19.59 / 24.37 dB, tower_yard s1 14.83 / 22.23 -> 15.85 /
    22.64, monument s2 16.25 / 17.69 -> 15.97 / 17.57. Of the worst 16 views' squared error at
    40 m the ground 40 m or more away is then <= 0.4 %, the sky under the horizon (past the
    simulator's ground, which ends 60 m out) 1-18 %, and the rest is near geometry and the sky
    above the horizon, which flight I's downward views barely saw (5-74 %). Drawn by the environment map alone
    instead (a function of direction only), 40 m: courtyard 13.92, tower_yard 17.26, monument
    14.80 (60 m — where the simulator's ground ends: 17.49 / 19.67 / 15.88) — the map cannot
    be the ground near and far at once. The texture alone, not added to the map: monument
    13.92 (its sky, which flight I barely sees, had learnt its colour from the band under the
    horizon). Wrong for anything that stands out there (it is drawn flat on the ground) and
    for a ground that is not level. inf (off) by default; the mission sets it
    (``MissionConfig.nerf``)."""
    ground_z_m: float = 0.0
    """the ground plane's height for ``far_ground_m`` (world units; a drone's local ENU frame
    starts on the ground)"""

    def __post_init__(self):
        if not 0.0 <= self.horizon_margin_deg < 90.0:
            raise ValueError(f"horizon_margin_deg must lie in [0, 90) degrees, got {self.horizon_margin_deg}")
        if not self.far_ground_m > 0:
            raise ValueError(f"far_ground_m must be > 0 (inf: off), got {self.far_ground_m}")
        if not math.isfinite(self.ground_z_m):
            raise ValueError(f"ground_z_m must be finite, got {self.ground_z_m}")

    def sky(self, norm=None) -> np.ndarray:
        """Where samples beyond the box are skipped: (grid z above which, direction z from
        which, normalised ground z, normalised radius beyond which the ground is far) — ray
        directions are unit vectors, so the second is the sine of an elevation. ``norm`` (a
        SceneNorm) is needed only when ``far_ground_m`` is finite."""
        top = 1.0 if self.open_sky else np.inf
        on = bool(self.open_sky and self.sky_from_horizon)
        rising = -np.sin(np.radians(self.horizon_margin_deg)) if on else np.inf
        ground, radius = 0.0, np.inf
        if on and math.isfinite(self.far_ground_m):
            if norm is None:
                raise ValueError("SamplerConfig.sky: far_ground_m is finite, so the scene's normalisation is needed")
            ground = (self.ground_z_m - norm.center[2]) / norm.half_size
            radius = self.far_ground_m / norm.half_size
        return np.array([top, rising, ground, radius], np.float64)


@dataclass
class Samples:
    ray_id: torch.Tensor  #: (S,) long, non-decreasing
    t: torch.Tensor  #: (S,) distance along the (normalised) ray
    delta: torch.Tensor  #: (S,) segment length
    xg: torch.Tensor  #: (S, 3) grid-space position


def far_ground(o: torch.Tensor, d: torch.Tensor, ground: float, radius: float):
    """Which rays (normalised ``o``, unit ``d``) fall to the ground plane ``z = ground`` farther
    than ``radius`` from the centre, horizontally (:attr:`SamplerConfig.far_ground_m`; the
    kernels' ``_above_sky`` decides the same): (mask (R,), where each lands (R, 2), its distance
    from the centre (R,))."""
    dz = d[:, 2]
    tg = (ground - o[:, 2]) / torch.where(dz < 0, dz, torch.full_like(dz, -1.0))
    p = o[:, :2] + tg[:, None] * d[:, :2]
    r = p.norm(dim=-1)
    return (dz < 0) & (tg > 0) & (r > radius), p, r


def ray_box(o: torch.Tensor, d: torch.Tensor, half) -> tuple[torch.Tensor, torch.Tensor]:
    """Entry and exit distances of rays through the box [-half, half] (exit < entry: miss)."""
    half = torch.as_tensor(half, dtype=o.dtype, device=o.device)
    inv = 1.0 / torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)
    t1 = (-half - o) * inv
    t2 = (half - o) * inv
    return torch.minimum(t1, t2).amax(-1), torch.maximum(t1, t2).amin(-1)


class OccupancyGrid:
    def __init__(self, res: int, bound: float, device: torch.device | str = "cpu"):
        self.res = res  # vertices per axis; cells = res - 1
        self.bound = bound
        self.occ = torch.ones((res - 1,) * 3, dtype=torch.bool, device=device)
        self.carved = None  # optional (res-1)^3 bool: known empty

    def to(self, device: torch.device | str) -> "OccupancyGrid":
        """This grid, moved to ``device`` (in place; returns itself)."""
        self.occ = self.occ.to(device)
        if self.carved is not None:
            self.carved = self.carved.to(device)
        return self

    def cell_index(self, xg: torch.Tensor) -> torch.Tensor:
        u = ((xg + self.bound) * ((self.res - 1) / (2 * self.bound))).floor().long().clamp(0, self.res - 2)
        return (u[:, 0] * (self.res - 1) + u[:, 1]) * (self.res - 1) + u[:, 2]

    def lookup(self, xg: torch.Tensor) -> torch.Tensor:
        return self.occ.view(-1)[self.cell_index(xg)]

    @torch.no_grad()
    def update(self, vertex_density: torch.Tensor, step: float, threshold: float) -> float:
        """Recompute from the field's vertex densities; returns the occupied fraction."""
        alpha = 1 - torch.exp(-vertex_density * step)
        cell = F.max_pool3d(alpha[None, None], kernel_size=2, stride=1)[0, 0]
        occ = cell > threshold
        if self.carved is not None:
            occ &= ~self.carved
        self.occ = occ
        return float(occ.float().mean())


def step_size(norm, res: int, cfg: SamplerConfig) -> float:
    """``step_ratio`` of the finest voxel side, in normalised units."""
    cells_per_unit = (res - 1) / (4.0 if norm.contracted else 2.0) * norm.inner_scale
    return cfg.step_ratio * min(norm.extent) / cells_per_unit


def march_params(norm, occ: OccupancyGrid, res: int, cfg: SamplerConfig, coarse=None):
    """The numba kernels' :class:`._kernels.March` for a scene: its step, occupancy, contraction,
    outer samples and open sky; ``coarse`` (flat occupancy of blocks, their number per side, the
    block's side in cells) lets the march jump empty blocks, none without it."""
    from . import _kernels

    cells = occ.res - 1
    flat, coarse_cells, block = coarse if coarse is not None else (np.ones(1, bool), 1, cells)
    return _kernels.March(float(step_size(norm, res, cfg)), occ.occ.view(-1).numpy(), int(cells), float(occ.bound),
                          float(norm.kernel_contraction), int(cfg.n_outer), float(cfg.far),
                          np.asarray(cfg.sky(norm), np.float64), float(cfg.near),
                          1.0 / np.asarray(norm.extent, np.float64), flat, int(coarse_cells), int(block))


@torch.no_grad()
def sample_rays(o: torch.Tensor, d: torch.Tensor, norm, occ: OccupancyGrid, res: int,
                cfg: SamplerConfig, jitter: torch.Generator | None, backend: str = "torch") -> Samples:
    """Samples for normalised rays (o, d) (R, 3); ``norm`` (a SceneNorm) maps to grid space."""
    n = len(o)
    contracted = norm.contracted
    step = step_size(norm, res, cfg)
    t0, t1 = ray_box(o, d, norm.extent)
    t0 = t0.clamp(min=cfg.near)
    dev = o.device
    # the jitter is drawn on the CPU from the trainer's generator (seeded: the same samples on
    # any device), then moved
    u = torch.rand(n, generator=jitter, device=jitter.device).to(dev) if jitter is not None else torch.full((n,), 0.5, device=dev)
    if backend == "numba":
        from . import _kernels

        rays = _kernels.Rays(o.contiguous().numpy(), d.contiguous().numpy(), t0.numpy(), t1.numpy(), u.numpy())
        out = _kernels.march(rays, march_params(norm, occ, res, cfg))
        return Samples(*(torch.from_numpy(a) for a in out))
    counts = ((t1 - t0) / step).ceil().clamp(min=0).long()
    rid = torch.repeat_interleave(torch.arange(n, device=dev), counts)
    first = torch.cumsum(counts, 0) - counts
    k = torch.arange(len(rid), device=dev) - first[rid]
    t = t0[rid] + (k + u[rid]) * step
    inside = t < t1[rid]
    rid, t = rid[inside], t[inside]
    delta = torch.full_like(t, step)
    if contracted and cfg.n_outer > 0:
        # rays that miss the box start their outer samples at the camera's own distance from
        # the centre (starting at ``near`` would spend most of them right at the lens)
        t_exit = torch.where(t1 > t0, t1, o.norm(dim=-1)).clamp(min=cfg.near)[:, None]
        s = (torch.arange(cfg.n_outer + 1, dtype=torch.float32, device=dev) / cfg.n_outer)[None] * (1 - t_exit / cfg.far)
        edges = t_exit / (1 - s)
        t_out = 0.5 * (edges[:, 1:] + edges[:, :-1])
        seg = edges[:, 1:] - edges[:, :-1]
        top, rising, ground, radius = cfg.sky(norm)
        keep = ((o[:, 2:3] + d[:, 2:3] * t_out) / norm.extent[2] <= top) & (d[:, 2:3] < rising)  # open sky: none there
        if np.isfinite(radius):  # descending to far ground: the far ground's
            keep &= ~far_ground(o, d, ground, radius)[0][:, None]
        rid = torch.cat([rid, torch.arange(n, device=dev)[:, None].expand(-1, cfg.n_outer)[keep]])
        t = torch.cat([t, t_out[keep]])
        delta = torch.cat([delta, seg[keep]])
        order = torch.argsort(rid, stable=True)
        rid, t, delta = rid[order], t[order], delta[order]
    xg = norm.norm_to_grid(o[rid] + d[rid] * t[:, None])
    keep = occ.lookup(xg)
    return Samples(rid[keep], t[keep], delta[keep], xg[keep])
