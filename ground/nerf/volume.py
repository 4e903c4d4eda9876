"""Volume rendering over ragged samples (each ray has its own number), and a dense reference.

Samples are flat and grouped by ray (``ray_id`` non-decreasing). Transmittance uses a float64
running sum so that the subtraction per ray stays exact over hundreds of thousands of samples.
"""

from __future__ import annotations

import torch

__all__ = ["composite", "composite_transmittance", "composite_reference", "distortion"]


def composite(sigma: torch.Tensor, delta: torch.Tensor, ray_id: torch.Tensor, n_rays: int):
    """Per-sample weights (S,) from densities and segment lengths; samples sorted by ray."""
    tau = sigma * delta
    return composite_transmittance(sigma, delta, ray_id, n_rays) * (1 - torch.exp(-tau))


def composite_transmittance(sigma: torch.Tensor, delta: torch.Tensor, ray_id: torch.Tensor, n_rays: int):
    """Transmittance in front of each sample (S,)."""
    tau = sigma * delta
    cs = torch.cumsum(tau.double(), 0)
    excl = cs - tau.double()
    if len(ray_id):
        start = excl[_ray_starts(ray_id, n_rays).clamp(max=len(excl) - 1)][ray_id]
    else:
        start = excl
    return torch.exp(-(excl - start)).to(sigma.dtype)


def _ray_starts(ray_id: torch.Tensor, n_rays: int) -> torch.Tensor:
    counts = torch.bincount(ray_id, minlength=n_rays)
    first = torch.zeros(n_rays, dtype=torch.long, device=ray_id.device)
    first[1:] = torch.cumsum(counts, 0)[:-1]
    return first


def distortion(w: torch.Tensor, t: torch.Tensor, delta: torch.Tensor, ray_id: torch.Tensor, n_rays: int,
               inner: torch.Tensor) -> torch.Tensor:
    """Per-ray distortion (mip-NeRF 360's loss), (R,): ``sum_ij w_i w_j |t_i - t_j| + 1/3 sum_i
    w_i^2 delta_i`` over the samples marked ``inner`` (those inside the box of interest, where
    distance along the ray is a fair measure; samples sorted by ray, then distance). Small when
    each ray's weight sits in one thin interval: it discourages the soft, layered surfaces and
    floaters with which a grid can fit each training view on its own."""
    wi = torch.where(inner, w, torch.zeros_like(w)).double()
    td = t.double()
    cw, cs = torch.cumsum(wi, 0) - wi, torch.cumsum(wi * td, 0) - wi * td  # exclusive, over all rays
    if len(ray_id):
        first = _ray_starts(ray_id, n_rays).clamp(max=len(wi) - 1)[ray_id]
        cw, cs = cw - cw[first], cs - cs[first]
    per = wi * (2 * (td * cw - cs) + wi * delta.double() / 3)
    return torch.zeros(n_rays, dtype=torch.float64, device=w.device).index_add(0, ray_id, per).to(w.dtype)


def composite_reference(sigma: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Weights for dense (R, K) samples: the textbook formula."""
    alpha = 1 - torch.exp(-sigma * delta)
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1 - alpha[:, :-1] + 1e-10], 1), 1)
    return alpha * trans
