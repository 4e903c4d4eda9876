"""Volume rendering over ragged samples (each ray has its own number), and a dense reference.

Samples are flat and grouped by ray (``ray_id`` non-decreasing). Transmittance uses a float64
running sum so that the subtraction per ray stays exact over hundreds of thousands of samples.
"""

from __future__ import annotations

import torch

__all__ = ["composite", "composite_transmittance", "composite_reference"]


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
        first = torch.zeros(n_rays, dtype=torch.long, device=sigma.device)
        counts = torch.bincount(ray_id, minlength=n_rays)
        first[1:] = torch.cumsum(counts, 0)[:-1]
        start = excl[first.clamp(max=len(excl) - 1)][ray_id]
    else:
        start = excl
    return torch.exp(-(excl - start)).to(sigma.dtype)


def composite_reference(sigma: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Weights for dense (R, K) samples: the textbook formula."""
    alpha = 1 - torch.exp(-sigma * delta)
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1 - alpha[:, :-1] + 1e-10], 1), 1)
    return alpha * trans
