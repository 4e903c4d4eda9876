"""The radiance field: a dense vertex grid of density and spherical-harmonic colour.

Two tables hold, at every vertex, a raw density (R^3, 1) and SH colour coefficients
(R^3, 3 * (deg + 1)^2); points are looked up by trilinear interpolation (:mod:`.grid`), so a
training step touches, and updates, only the vertices near its samples. They are separate so
that a cheap density-only pass can find which samples matter before colour is looked up. Density is
``softplus(raw + shift)`` per unit of normalised length; colour is ``sigmoid(SH . coeffs)``.

The grid spans [-1, 1]^3 of normalised scene coordinates when the scene is bounded, or
[-2, 2]^3 of *contracted* coordinates when it is not: inside the unit cube points are left as
they are, outside ``x -> (2 - 1/|x|_inf) x / |x|_inf`` (mip-NeRF 360's contraction with the
L-inf norm, as nerfstudio does for its grids), so the whole unbounded world fits in the grid.
The unit cube (the box of interest) may take more or less than that half of the grid:
:func:`contract`'s ``inner``, set by :attr:`.model.SceneNorm.inner_share`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from .grid import corner_indices
from .sh import n_coeffs, sh_basis

# The numba kernels (:mod:`._kernels`, compiled on first use) are imported where the CPU backend runs.

__all__ = ["FieldConfig", "GridField", "GradSink", "contract", "resolve_backend"]


def resolve_backend(name: str, device: torch.device) -> str:
    if name not in ("auto", "numba", "torch"):
        raise ValueError(f"backend must be auto, numba or torch, got {name!r}")
    if name == "auto":
        if device.type != "cpu":
            return "torch"
        try:
            import numba  # noqa: F401
        except ImportError:
            return "torch"
        return "numba"
    if name == "numba" and device.type != "cpu":
        raise ValueError("the numba backend runs on the CPU only")
    return name


class GradSink:
    """Dense gradient buffers and touched-row flags the numba backward writes into."""

    def __init__(self, n_rows: int, n_colour: int):
        self.n_rows = n_rows
        self.density = np.zeros((n_rows, 1), np.float32)
        self.colour = np.zeros((n_rows, n_colour), np.float32)
        self.flag = np.zeros(n_rows, np.bool_)


class _NumbaLookup(torch.autograd.Function):
    """Trilinear lookup of both tables; the backward accumulates into the field's GradSink
    (consumed by :class:`.optim.GridAdam`) instead of returning table gradients, and returns the
    points' gradient when they need one (refined cameras)."""

    @staticmethod
    def forward(ctx, xg, density, colour, field):
        from . import _kernels

        x = xg.detach().contiguous().numpy()
        out_d = np.empty(len(x), np.float32)
        out_c = np.empty((len(x), colour.shape[1]), np.float32)
        tables = density.detach().numpy(), colour.detach().numpy()
        _kernels.grid_forward(x, field.res, field.bound, *tables, out_d, out_c)
        ctx.x, ctx.tables = x, tables
        ctx.field = field
        return torch.from_numpy(out_d), torch.from_numpy(out_c)

    @staticmethod
    def backward(ctx, g_d, g_c):
        from . import _kernels

        f = ctx.field
        sink = f.ensure_grad_sink()
        g_d, g_c = g_d.contiguous().numpy(), g_c.contiguous().numpy()
        _kernels.grid_backward(ctx.x, f.res, f.bound, g_d, g_c, sink.density, sink.colour, sink.flag)
        g_x = None
        if ctx.needs_input_grad[0]:  # the points moved with refined cameras
            g_x = np.empty_like(ctx.x)
            _kernels.grid_position_grad(ctx.x, f.res, f.bound, *ctx.tables, g_d, g_c, g_x)
            g_x = torch.from_numpy(g_x)
        return g_x, None, None, None


@dataclass(frozen=True)
class FieldConfig:
    """Grid resolution schedule and colour model."""

    res_schedule: tuple[int, ...] = (48, 96, 160)
    """vertices per axis, coarse to fine; the grid doubles at ``upsample_at``"""
    upsample_at: tuple[float, ...] = (0.12, 0.35)
    """fractions of the training budget at which to move to the next resolution"""
    sh_degree: int = 0
    """spherical-harmonic degree of the view-dependent colour (0 = diffuse). 0 by default: on
    a 2-core CPU the 4x smaller colour grid trains twice the steps, worth +1.9 dB held-out on
    the courtyard scene at 60 s (23.5 vs 21.6 dB); raise it for glossy real captures"""
    density_shift: float = -3.0
    """added to the raw density before softplus: small initial density everywhere"""
    backend: str = "auto"
    """'numba' (fused CPU kernels), 'torch' (embedding_bag; any device), or 'auto' (numba on CPU)"""

    def __post_init__(self):
        r = self.res_schedule
        if not r or any(isinstance(v, bool) or not isinstance(v, int) or not 4 <= v <= 512 for v in r) \
                or list(r) != sorted(r):
            raise ValueError(f"res_schedule must be whole numbers of vertices per axis in [4, 512], coarse to fine, got {r!r}")
        if any(not 0.0 < f < 1.0 for f in self.upsample_at) or list(self.upsample_at) != sorted(self.upsample_at):
            raise ValueError(f"upsample_at must be increasing fractions of the budget in (0, 1), got {self.upsample_at!r}")
        if isinstance(self.sh_degree, bool) or self.sh_degree not in (0, 1, 2, 3):
            raise ValueError(f"sh_degree must be 0, 1, 2 or 3, got {self.sh_degree!r}")
        if self.backend not in ("auto", "numba", "torch"):
            raise ValueError(f"backend must be 'auto', 'numba' or 'torch', got {self.backend!r}")


def contract(x: torch.Tensor, inner: float = 1.0) -> torch.Tensor:
    """L-inf scene contraction: R^3 -> [-2, 2]^3. The unit cube is scaled to [-inner, inner]
    (``inner`` in (0, 2); 1, mip-NeRF 360's, is the identity there), everything beyond it
    squeezed into the shell between: ``x -> (2 - (2 - inner) / |x|_inf) x / |x|_inf``."""
    n = x.abs().amax(-1, keepdim=True).clamp(min=1e-9)
    return torch.where(n <= 1, inner * x, (2 - (2 - inner) / n) * x / n)


class GridField(torch.nn.Module):
    def __init__(self, cfg: FieldConfig, contracted: bool, res: int | None = None,
                 device: torch.device | str = "cpu"):
        super().__init__()
        self.cfg = cfg
        self.contracted = contracted
        self.bound = 2.0 if contracted else 1.0
        self.res = res or cfg.res_schedule[0]
        self.n_sh = n_coeffs(cfg.sh_degree)
        self.density = torch.nn.Parameter(torch.zeros(self.res**3, 1, device=device))
        self.colour = torch.nn.Parameter(torch.zeros(self.res**3, 3 * self.n_sh, device=device))
        self.backend = resolve_backend(cfg.backend, self.density.device)
        self.grad_sink = None  # numba backend: dense gradient buffers + touched-row flags

    def ensure_grad_sink(self) -> "GradSink":
        if self.grad_sink is None or self.grad_sink.n_rows != self.res**3:
            self.grad_sink = GradSink(self.res**3, self.colour.shape[1])
        return self.grad_sink

    @property
    def device(self) -> torch.device:
        return self.density.device

    def density_only(self, xg: torch.Tensor) -> torch.Tensor:
        """Density at grid points, no gradient (the pass that finds hidden samples); on the
        device of ``xg``, wherever the field lives."""
        if xg.device != self.device:
            return self.density_only(xg.to(self.device)).to(xg.device)
        with torch.no_grad():
            if self.backend == "numba":
                from . import _kernels

                raw = np.empty(len(xg), np.float32)
                _kernels.grid_density(xg.numpy(), self.res, self.bound, self.density.detach().numpy(), raw)
                raw = torch.from_numpy(raw)
            else:
                rows, w = self.corners(xg)
                raw = F.embedding_bag(rows, self.density, per_sample_weights=w, mode="sum")[:, 0]
            return F.softplus(raw + self.cfg.density_shift)

    def query(self, xg: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density (P,) and colour (P, 3) at grid points seen along ``dirs`` (P, 3)."""
        if self.backend == "numba":
            raw_d, raw_c = _NumbaLookup.apply(xg, self.density, self.colour, self)
        else:
            rows, w = self.corners(xg)
            sparse = self.training
            raw_d = F.embedding_bag(rows, self.density, per_sample_weights=w, mode="sum", sparse=sparse)[:, 0]
            raw_c = F.embedding_bag(rows, self.colour, per_sample_weights=w, mode="sum", sparse=sparse)
        sigma = F.softplus(raw_d + self.cfg.density_shift)
        coeffs = raw_c.view(-1, 3, self.n_sh)
        rgb = torch.sigmoid((coeffs * sh_basis(dirs, self.cfg.sh_degree)[:, None, :]).sum(-1))
        return sigma, rgb

    def corners(self, xg: torch.Tensor):
        return corner_indices(xg, self.res, self.bound)

    def vertex_density(self) -> torch.Tensor:
        """Density at every vertex, (R, R, R)."""
        return F.softplus(self.density.detach()[:, 0] + self.cfg.density_shift).view(self.res, self.res, self.res)

    def vertex_positions(self) -> torch.Tensor:
        """Grid-space coordinates of every vertex, (R^3, 3) in table order."""
        lin = torch.linspace(-self.bound, self.bound, self.res, device=self.device)
        g = torch.stack(torch.meshgrid(lin, lin, lin, indexing="ij"), -1)
        return g.view(-1, 3)

    @torch.no_grad()
    def upsample(self, res: int) -> None:
        """Move to a finer grid by trilinear interpolation of the current one."""

        def up(t: torch.Tensor) -> torch.nn.Parameter:
            c = t.shape[1]
            g = t.detach().view(self.res, self.res, self.res, c).permute(3, 0, 1, 2)[None]
            g = F.interpolate(g, size=(res, res, res), mode="trilinear", align_corners=True)
            return torch.nn.Parameter(g[0].permute(1, 2, 3, 0).reshape(res**3, c).contiguous())

        self.density, self.colour = up(self.density), up(self.colour)
        self.res = res
        self.grad_sink = None
