"""The NeRF model: scene normalisation + grid field + sampler + background + per-image terms.

Pieces beyond the field, each optional:

* **background**: the colour the dataset declares (Blender's white) when it declares one;
  otherwise a learned environment map (SH degree 3 of the ray direction) for what lies beyond
  the contracted grid (sky) — and, with the sampler's ``far_ground_m``, a **far ground**: a ray
  that leaves the box falling to the ground plane beyond that radius shows a learned polar
  texture of the ground where it lands (azimuth x 1 - radius / distance, three levels from a
  ring-only profile to 64 x 16 cells, whose logits add to the environment map's for the ray's
  direction: a cell no training ray reached shows what the map would).
* **appearance**: a per-image affine colour transform (3x3 + bias, starting at identity) —
  the grid-engine counterpart of Nerfacto's appearance embeddings, absorbing exposure and
  white-balance changes between drone frames. The transforms are centred (each image's minus
  their mean): left free, they drift together (measured on a courtyard survey: every image's
  transform darkened red by ~0.06) and the field's colours drift the other way, so a novel
  view rendered with the identity came out ~15/255 too red — 1.4 dB of held-out PSNR. Centred,
  the identity that novel views use *is* the average image's transform (nerfstudio's
  ``use_average_appearance_embedding``, made exact).
* **pose refinement**: a per-image rotation (axis-angle, about the camera's centre) and
  translation (world units) added to the camera, learned with the rest from
  ``TrainConfig.pose_refine_from`` of the budget on (drone poses are noisy), and kept centred,
  as the colour transforms are: a turn or shift of every camera at once would move the
  world's frame, in which held-out and planned poses are given. It learns through the
  samples' positions, which move with the rays (docs/experiments/pose-refinement.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .field import FieldConfig, GridField, contract
from .sampler import OccupancyGrid, SamplerConfig, march_params, ray_box, sample_rays, step_size
from .sampler import far_ground as far_ground_rays
from .sh import sh_basis
from .volume import composite, composite_transmittance, distortion

# The numba kernels (:mod:`._kernels`, compiled on first use) are imported where the CPU backend runs.

__all__ = ["SceneNorm", "ModelConfig", "NerfModel", "RenderResult"]


@dataclass(frozen=True)
class SceneNorm:
    """World -> normalised -> grid coordinates.

    ``x_n = (x - center) / half_size``; the region of interest is the box |x_n| <= extent
    (extent <= 1 per axis: a flat drone scene gets a flat box, so cameras above it are outside
    it and the air between them and the scene holds no samples); grid coordinates are
    ``x_n / extent``, contracted beyond the unit cube when the scene is unbounded — and then
    the box takes ``inner_share`` of the grid's vertices along each axis, the contracted world
    beyond it the rest (:func:`.field.contract` with ``inner_scale``).
    """

    center: tuple[float, float, float]
    half_size: float
    contracted: bool
    extent: tuple[float, float, float] = (1.0, 1.0, 1.0)
    inner_share: float = 0.5
    """unbounded scenes: the share of the grid, along each axis, given to the box of interest
    (0.5: mip-NeRF 360's contraction, half the grid for the world beyond)"""

    def __post_init__(self):
        if not 0.0 < float(self.inner_share) < 1.0:
            raise ValueError(f"inner_share must lie strictly between 0 and 1, got {self.inner_share}")

    @property
    def inner_scale(self) -> float:
        """Grid coordinate of the box's faces: 2 * inner_share when contracted, else 1."""
        return 2.0 * float(self.inner_share) if self.contracted else 1.0

    @property
    def kernel_contraction(self) -> float:
        """What the numba kernels take for contraction: 0 bounded, else the inner scale."""
        return self.inner_scale if self.contracted else 0.0

    def to_norm(self, o: torch.Tensor) -> torch.Tensor:
        return (o - torch.tensor(self.center, dtype=o.dtype, device=o.device)) / self.half_size

    def to_world(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.half_size + torch.tensor(self.center, dtype=x.dtype, device=x.device)

    def norm_to_grid(self, x_n: torch.Tensor) -> torch.Tensor:
        x = x_n / torch.tensor(self.extent, dtype=x_n.dtype, device=x_n.device)
        return contract(x, self.inner_scale) if self.contracted else x

    def grid_to_norm(self, xg: torch.Tensor) -> torch.Tensor:
        """Inverse of ``norm_to_grid`` inside the box (|xg| <= ``inner_scale``)."""
        return xg / self.inner_scale * torch.tensor(self.extent, dtype=xg.dtype, device=xg.device)

    def to_dict(self) -> dict:
        return {"center": list(self.center), "half_size": self.half_size, "contracted": self.contracted,
                "extent": list(self.extent), "inner_share": self.inner_share}

    @classmethod
    def from_dict(cls, d: dict) -> "SceneNorm":
        return cls(tuple(d["center"]), float(d["half_size"]), bool(d["contracted"]),
                   tuple(d.get("extent", (1.0, 1.0, 1.0))), float(d.get("inner_share", 0.5)))


@dataclass(frozen=True)
class ModelConfig:
    field: FieldConfig = FieldConfig()
    sampler: SamplerConfig = SamplerConfig()
    appearance: bool = True
    """per-image affine colour correction"""
    pose_refine: bool = False
    """learn per-image camera corrections"""
    sky_profile: int = 0
    """cells of a learned **sky profile** (0: none): a logit per colour channel as a function
    of the ray's elevation alone, added to the environment map's for a ray that rises (none
    under the horizon: what a view sees there depends on its height — from 2 m up the
    simulator's ground ends 1.9 degrees down, from 6 m 5.7 — which a profile of direction
    would carry to every height; one that did painted the sky over the ground's last metres
    in every view from 6 m). Its cells are even in ``sqrt(z)`` of the unit direction's up
    component (z-up frame), fine near the horizon where a sky's colour changes fastest,
    linearly interpolated. A sky is much the same all round the horizon, and
    the profile carries what a few views saw of it to every azimuth, where the degree-3
    harmonics of the map, fitted to the directions the views looked in, say anything at all
    (a survey's downward views see the sky near the horizon only at the top of a few frames).
    The mission uses 8 (``MissionConfig.nerf``; docs/experiments/sky-profile.md): 32 cells were
    as good where the sky was seen widely and worse where a survey saw a thin band of it
    (courtyard: 5 cells trained, the rest left at zero beside them); the harmonics held down by
    an L2 penalty of 1e-3, so that the profile took the whole sky, cost courtyard's flight I
    2.6 dB (the map also draws the band under the horizon)."""
    antialias: bool | None = None
    """adaptive anti-aliasing (None = by the training preset: on for objects, off for scenes):
    at high-contrast pixels (:func:`.rays.contrast_edges` of the training image, or of the first
    render of a novel view) the pixel is the mean of its centre ray and ``antialias_rays``
    sub-pixel rays (:data:`.rays.SUBPIXEL_OFFSETS`), in training and in rendering alike — a
    camera integrates its pixel's footprint, so one ray at the centre aliases at silhouettes
    (the totem's silhouette band: 6.5 % of its pixels, 52 % of the held-out squared error at
    30.0 dB; 43 % at 34.9 dB on its box-filtered dataset)"""
    antialias_rays: int = 8
    """sub-pixel rays added at an anti-aliased pixel: 2, 3, 4 or 8; eight train on four for
    ``TrainConfig.antialias_warmup`` of the budget first. Totem (Blender format, 100x100, pixels
    the mean of 4x4 samples as a path tracer's are; 2-core CPU): 600 s, eight +0.8 dB over four;
    180 s, eight after the warm-up level with four or above it (+0.09, +0.78 in two pairs run
    back to back), rendering at 23-31 views/s since the march crosses an empty block in one step
    (docs/experiments/nerf-headroom.md). 3 rays lost 1 dB to 4 at 180 s, none 2.7 dB."""
    antialias_contrast: float = 0.05
    """colour span in a 3x3 neighbourhood above which a pixel is anti-aliased (totem: 40 % of
    the training pixels; at 0.2, 22 %, the silhouettes only, and 0.24 dB less at 180 s:
    docs/experiments/nerf-headroom.md)"""

    def __post_init__(self):
        p = self.sky_profile
        if isinstance(p, bool) or not isinstance(p, int) or p < 0 or p == 1:
            raise ValueError(f"sky_profile must be 0 (none) or a whole number of cells >= 2, got {p!r}")
        if self.antialias_rays not in (2, 3, 4, 8):
            raise ValueError(f"antialias_rays must be 2, 3, 4 or 8, got {self.antialias_rays!r}")


@dataclass
class RenderResult:
    rgb: torch.Tensor  #: (R, 3)
    depth: torch.Tensor  #: (R,) expected distance along the ray, world units
    acc: torch.Tensor  #: (R,) accumulated opacity
    n_samples: int
    distortion: torch.Tensor | None = None  #: (R,) training only: see :func:`.volume.distortion`


def _rotvec_to_matrix(r: torch.Tensor) -> torch.Tensor:
    """Rodrigues: (N, 3) axis-angle -> (N, 3, 3)."""
    theta = r.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    k = r / theta
    kx, ky, kz = k.unbind(-1)
    zero = torch.zeros_like(kx)
    kmat = torch.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], -1).view(-1, 3, 3)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    return torch.eye(3, device=r.device)[None] + s * kmat + (1 - c) * (kmat @ kmat)


class NerfModel(torch.nn.Module):
    def __init__(self, cfg: ModelConfig, norm: SceneNorm, n_images: int, background: np.ndarray | None,
                 res: int | None = None, device: torch.device | str = "cpu"):
        super().__init__()
        self.cfg = cfg
        self.norm = norm
        self.field = GridField(cfg.field, norm.contracted, res, device)
        self.occupancy = OccupancyGrid(self.field.res, self.field.bound, device)
        self.fixed_background = (None if background is None
                                 else torch.as_tensor(background, dtype=torch.float32, device=device))
        self.env = torch.nn.Parameter(torch.zeros(3, 16, device=device))
        if cfg.sky_profile < 0 or cfg.sky_profile == 1:
            raise ValueError(f"sky_profile must be 0 (none) or at least 2 cells, got {cfg.sky_profile}")
        self.sky = torch.nn.Parameter(torch.zeros(3, cfg.sky_profile, device=device))  # (ModelConfig.sky_profile)
        # the far ground (SamplerConfig.far_ground_m): logits of a polar texture, coarse + fine
        self.ground = torch.nn.ParameterList([torch.nn.Parameter(torch.zeros(1, 3, b, a, device=device))
                                              for a, b in GROUND_TEXTURE])
        self.appearance = torch.nn.Parameter(torch.zeros(n_images, 3, 4, device=device))
        self.pose_delta = torch.nn.Parameter(torch.zeros(n_images, 6, device=device))

    @property
    def device(self) -> torch.device:
        return self.field.device

    # -- pieces

    def background(self, o: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """What a ray (normalised origin ``o``, unit direction ``d``) sees behind the field: the
        declared colour; or the far ground's texture, where the sampler left the ray to the far
        ground (see :meth:`far_ground`); or the environment map."""
        if self.fixed_background is not None:
            return self.fixed_background.expand(len(d), 3)
        env = (self.env[None] * sh_basis(d, 3)[:, None, :]).sum(-1)
        if self.sky.shape[1]:
            env = env + self.sky_logit(d)
        far, uv = self.far_ground(o, d)
        if far is None or not bool(far.any()):
            return torch.sigmoid(env)
        idx = torch.nonzero(far)[:, 0]
        logit = env[idx] + sum(_wrap_sample(tex, uv[idx]) for tex in self.ground)
        return torch.sigmoid(env.index_copy(0, idx, logit))

    def sky_logit(self, d: torch.Tensor) -> torch.Tensor:
        """The sky profile's logits (R, 3) for unit directions ``d`` (see ``ModelConfig.sky_profile``)."""
        z = d[:, 2].detach()  # (no gradient to a refined pose: sqrt's is infinite at the horizon)
        k = self.sky.shape[1]
        x = z.clamp(0.0, 1.0).sqrt() * (k - 1)
        i0 = x.floor().clamp(0, k - 2).long()
        w = (x - i0)[:, None].to(self.sky.dtype)
        above = (z[:, None] > 0).to(self.sky.dtype)
        cells = self.sky.T  # (k, 3)
        return (cells[i0] * (1 - w) + cells[i0 + 1] * w) * above

    def far_ground(self, o: torch.Tensor, d: torch.Tensor):
        """Which rays meet the ground plane beyond the sampler's ``far_ground_m`` (as the
        sampler decides it: those rays take no samples once out of the box), and where on the
        far ground's polar texture: (azimuth / pi, 1 - 2 far_ground / distance from the centre),
        both in [-1, 1]. (None, None) when there is no far ground."""
        top, rising, ground, radius = self.cfg.sampler.sky(self.norm)
        if not np.isfinite(radius):
            return None, None
        far, p, r = far_ground_rays(o, d, ground, radius)
        uv = torch.stack([torch.atan2(p[:, 1], p[:, 0]) / np.pi, 1 - 2 * radius / r.clamp(min=radius)], -1)
        return far, uv.detach()

    def refine_rays(self, o: torch.Tensor, d: torch.Tensor, img: torch.Tensor):
        # ray geometry stays float32 under mixed precision: a bfloat16 direction is off by ~0.2 %
        with torch.autocast(o.device.type, enabled=False):
            delta = _rows(self.pose_delta, img).float()
            rot = _rotvec_to_matrix(delta[:, :3])
            return o + delta[:, 3:] / self.norm.half_size, (rot @ d.float()[..., None])[..., 0]

    def appearance_of(self, img: torch.Tensor) -> torch.Tensor:
        """Images' colour transforms, centred on their mean (see the module docstring)."""
        return _rows(self.appearance, img) - self.appearance.mean(0)

    def apply_appearance(self, rgb: torch.Tensor, img: torch.Tensor) -> torch.Tensor:
        a = self.appearance_of(img)
        return rgb + (a[:, :, :3] @ rgb[..., None])[..., 0] + a[:, :, 3]

    def step_size(self) -> float:
        """Sample spacing in normalised units: ``step_ratio`` of the finest voxel side."""
        return step_size(self.norm, self.field.res, self.cfg.sampler)

    def update_occupancy(self) -> float:
        return self.occupancy.update(self.field.vertex_density(), self.step_size(), self.cfg.sampler.threshold)

    # -- rendering

    COARSE_BLOCK = 16
    """The side, in occupancy cells, of the blocks whose empty runs the march jumps. The samples
    are the same at any size; 16 rendered the totem's views 18% faster than 8 (4: 46% slower)
    and a courtyard scene's 2% faster (docs/experiments/nerf-headroom.md)."""

    def _coarse_occupancy(self, block: int = COARSE_BLOCK):
        """Occupancy of ``block``^3-cell blocks, cached per occupancy grid: the cache holds the
        grid tensor it was made from (an update replaces the tensor; an ``id`` alone could be
        reused by the new one once the old is freed)."""
        occ = self.occupancy.occ
        if getattr(self, "_coarse_src", None) is not occ or self._coarse[2] != block:
            c = torch.nn.functional.max_pool3d(occ.float()[None, None], block, stride=block, ceil_mode=True)[0, 0] > 0
            self._coarse = (c.contiguous().view(-1).numpy(), int(c.shape[0]), block)
            self._coarse_src = occ
        return self._coarse

    def march_params(self):
        """The numba kernels' march (:func:`.sampler.march_params`), empty blocks jumped."""
        return march_params(self.norm, self.occupancy, self.field.res, self.cfg.sampler, self._coarse_occupancy())

    def shading(self, density: torch.Tensor, colour: torch.Tensor):
        """The numba kernels' view of the field's tables (:class:`._kernels.Shading`)."""
        from . import _kernels

        f = self.field
        return _kernels.Shading(int(f.res), density.detach().numpy(), colour.detach().numpy(), int(f.n_sh),
                                float(f.cfg.density_shift))

    @torch.no_grad()
    def render_fast(self, o_world: torch.Tensor, d_world: torch.Tensor) -> RenderResult:
        """Inference on the numba backend: one fused pass per ray with early termination
        (the same samples and formulas as :meth:`forward` without per-image terms)."""
        from . import _kernels
        o = self.norm.to_norm(o_world).contiguous()
        d = d_world.contiguous()
        f, sc = self.field, self.cfg.sampler
        t0, t1 = ray_box(o, d, self.norm.extent)
        t0 = t0.clamp(min=sc.near)
        n = len(o)
        rgb, depth, acc = np.zeros((n, 3), np.float32), np.zeros(n, np.float32), np.zeros(n, np.float32)
        basis = sh_basis(d, f.cfg.sh_degree).contiguous().numpy()
        rays = _kernels.Rays(o.numpy(), d.numpy(), t0.numpy(), t1.numpy(), np.full(n, 0.5, np.float32))
        _kernels.render_rays(rays, self.march_params(), self.shading(f.density, f.colour), basis,
                             sc.render_min_transmittance, rgb, depth, acc)
        rgb_t, acc_t = torch.from_numpy(rgb), torch.from_numpy(acc)
        rgb_t = rgb_t + (1 - acc_t)[:, None] * self.background(o, d)
        return RenderResult(rgb_t, torch.from_numpy(depth) * self.norm.half_size, acc_t, -1)

    def forward(self, o_world: torch.Tensor, d_world: torch.Tensor, img: torch.Tensor | None = None,
                jitter: torch.Generator | None = None, fused: bool | None = None) -> RenderResult:
        """Render rays given in world coordinates (unit directions).

        ``fused`` (default: when training on the numba backend, unless the rays need a gradient:
        refined cameras that learn, ``pose_delta.requires_grad``) marches, shades and composites
        each ray in one kernel, with its exact backward (:class:`_FusedRender`); otherwise the
        same samples and formulas run as separate torch steps. (Inference on the numba backend:
        :meth:`render_fast`.)"""
        o = self.norm.to_norm(o_world)
        d = d_world
        if img is not None and self.cfg.pose_refine:
            o, d = self.refine_rays(o, d, img)
            d = d / d.norm(dim=-1, keepdim=True)
        rays_learn = torch.is_grad_enabled() and (o.requires_grad or d.requires_grad)
        if fused is None:
            fused = self.field.backend == "numba" and not rays_learn and torch.is_grad_enabled()
        if fused:
            u = torch.rand(len(o), generator=jitter, device=jitter.device) if jitter is not None else torch.full((len(o),), 0.5)
            rgb, acc, depth, dist, n_samples = _FusedRender.apply(o.detach(), d.detach(), u, self.field.density,
                                                                  self.field.colour, self)
            rgb = rgb + (1 - acc)[:, None] * self.background(o, d)
            if img is not None and self.cfg.appearance:
                rgb = self.apply_appearance(rgb, img)
            return RenderResult(rgb, depth * self.norm.half_size, acc, n_samples, dist)
        s = sample_rays(o, d, self.norm, self.occupancy, self.field.res, self.cfg.sampler, jitter,
                        backend=self.field.backend)
        if rays_learn:
            # the sampler's points carry no gradient, and a refined camera learns through them:
            # the same points again, moving with the rays (each at its distance along its ray)
            s.xg = self.norm.norm_to_grid(o[s.ray_id] + d[s.ray_id] * s.t[:, None])
        n = len(o)
        # a density-only pass finds the samples hidden behind opaque ones; only the rest are
        # rendered (and get gradients): exact up to the dropped transmittance
        trans = composite_transmittance(self.field.density_only(s.xg), s.delta, s.ray_id, n)
        sc = self.cfg.sampler
        keep = trans > (sc.min_transmittance if torch.is_grad_enabled() else sc.render_min_transmittance)
        rid, t, delta = s.ray_id[keep], s.t[keep], s.delta[keep]
        sigma, colour = self.field.query(s.xg[keep], d[rid])
        w = composite(sigma, delta, rid, n)
        dist = None
        if torch.is_grad_enabled():
            t0, t1 = ray_box(o, d, self.norm.extent)
            dist = distortion(w, t, delta, rid, n, (t < t1[rid]) & (t1 > t0.clamp(min=self.cfg.sampler.near))[rid])
        dev = o.device
        rgb = torch.zeros(n, 3, device=dev).index_add(0, rid, (w[:, None] * colour).float())
        acc = torch.zeros(n, device=dev).index_add(0, rid, w.float())
        depth = torch.zeros(n, device=dev).index_add(0, rid, (w * t).float()) * self.norm.half_size
        rgb = rgb + (1 - acc)[:, None] * self.background(o, d)
        if img is not None and self.cfg.appearance:
            rgb = self.apply_appearance(rgb, img)
        return RenderResult(rgb, depth, acc, len(rid), dist)


GROUND_TEXTURE = ((1, 16), (16, 8), (64, 16))
"""the far ground's texture levels, (azimuth, radius) cells: their logits add up, so where no
training ray reached a fine cell the coarse level's colour shows"""


def _wrap_sample(tex: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Bilinear samples (N, 3) of ``tex`` (1, 3, rows, cols) at ``uv`` (N, 2) in [-1, 1], the
    columns (azimuth) wrapping round."""
    t = torch.cat([tex[..., -1:], tex, tex[..., :1]], -1)  # the last column before the first, and it after
    cols = tex.shape[-1]
    x = ((uv[:, 0] + 1) * cols + 2) / (cols + 2) - 1  # column i's centre at azimuth (i + 0.5) / cols of the turn
    g = torch.stack([x, uv[:, 1]], -1)[None, None]
    return torch.nn.functional.grid_sample(t, g, mode="bilinear", padding_mode="border", align_corners=False)[0, :, 0].T


def _rows(table: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``table[idx]`` whose backward sums each row's gradient in a fixed order: indexing's own
    backward (an accumulating ``index_put_``) adds them in the threads' order on a CPU, and a
    last-bit difference in the image terms grew into a different model within 20 steps, so two
    trainings of the same seed and steps disagreed. ``index_select``'s backward is
    ``index_add_``, deterministic on a CPU."""
    return torch.index_select(table, 0, idx)


class _FusedRender(torch.autograd.Function):
    """Training rays through the fused numba kernels; the backward writes the grid's gradient
    into the field's GradSink (consumed by :class:`.optim.GridAdam`), as the lookup does."""

    @staticmethod
    def forward(ctx, o, d, u, density, colour, model):
        from . import _kernels
        f, sc, norm = model.field, model.cfg.sampler, model.norm
        o, d = o.contiguous(), d.contiguous()
        t0, t1 = ray_box(o, d, norm.extent)
        t0 = t0.clamp(min=sc.near)
        step = model.step_size()
        n = len(o)
        span = np.where(t1.numpy() > t0.numpy(), t1.numpy().astype(np.float64) - t0.numpy(), 0.0)
        cap = (int(np.ceil(span.max() / step)) if n else 0) + (sc.n_outer if norm.contracted else 0) + 1
        basis = sh_basis(d, f.cfg.sh_degree).contiguous().numpy()
        rgb, acc, depth = np.empty((n, 3), np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
        counts = np.empty(n, np.int64)
        k = n * cap
        slots = _kernels.Slots(np.empty((k, 3), np.float32), np.empty(k, np.float32), np.empty(k, np.float32),
                               np.empty((k, 3), np.float32), np.empty(k, np.float32), np.empty(k, np.float32),
                               np.empty(k, np.float32))
        dist = np.empty(n, np.float32)
        _kernels.train_forward(_kernels.Rays(o.numpy(), d.numpy(), t0.numpy(), t1.numpy(), u.contiguous().numpy()),
                               model.march_params(), model.shading(density, colour), basis, sc.min_transmittance, cap,
                               rgb, acc, depth, dist, counts, slots)
        ctx.saved = (counts, cap, rgb, acc, basis, slots)
        ctx.field = f
        return (torch.from_numpy(rgb), torch.from_numpy(acc), torch.from_numpy(depth), torch.from_numpy(dist),
                int(counts.sum()))

    @staticmethod
    def backward(ctx, g_rgb, g_acc, g_depth, g_dist, _g_n):
        import numba

        from . import _kernels

        counts, cap, rgb, acc, basis, slots = ctx.saved
        f = ctx.field
        n_slots = len(slots.sigma)
        g_d = np.empty(n_slots, np.float32)  # only each ray's first counts[r] slots are written and read
        g_c = np.empty((n_slots, 3 * f.n_sh), np.float32)
        g_rgb = np.zeros((len(rgb), 3), np.float32) if g_rgb is None else g_rgb.contiguous().numpy()
        g_acc = np.zeros(len(acc), np.float32) if g_acc is None else g_acc.contiguous().numpy()
        g_dist = np.zeros(len(acc), np.float32) if g_dist is None else g_dist.contiguous().numpy()
        _kernels.train_backward(counts, cap, g_rgb, g_acc, g_dist, rgb, acc, basis, f.n_sh, slots, g_d, g_c)
        sink = f.ensure_grad_sink()
        _kernels.grid_backward_slots(slots.xg, counts, cap, f.res, f.bound, g_d, g_c, sink.density, sink.colour, sink.flag,
                                     numba.get_num_threads())
        ctx.saved = None
        return None, None, None, None, None, None
