"""The paper's low-quality filter, as an explicit spatial filter over the candidate lattice.

The paper marks a candidate low quality when the evaluator's probability is below 0.7, and
disregards "abrupt probability changes in close spatial proximity" (a render from inside an
object, a single outlier), keeping only regions where quality declines smoothly. It does not
say how; our reading, each step configurable:

1. **Outliers.** A candidate whose probability differs from the median of its lattice
   neighbours (26-neighbourhood, present candidates only) by more than ``max_jump`` is an
   abrupt change and is disregarded, whichever way it jumps.
2. **Smooth decline.** A remaining candidate is low quality when its own probability *and* the
   median over its neighbourhood (itself included) are below ``threshold`` — a low value
   that its neighbours do not share is not a region.
3. **Regions.** Low candidates are grouped by lattice connectivity; regions with fewer than
   ``min_region`` members are dropped.

A candidate with no neighbours at all cannot be judged smooth and is kept or dropped by
``keep_isolated``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["FilterConfig", "FilterResult", "spatial_filter"]


@dataclass(frozen=True)
class FilterConfig:
    threshold: float = 0.7
    max_jump: float = 0.4
    min_region: int = 2
    keep_isolated: bool = False


@dataclass
class FilterResult:
    low: np.ndarray  #: lattice bool: kept low-quality candidates
    outlier: np.ndarray  #: lattice bool: disregarded abrupt changes
    below: np.ndarray  #: lattice bool: raw probability < threshold
    smoothed: np.ndarray  #: lattice float: neighbourhood median (NaN where no candidate)
    regions: np.ndarray  #: lattice int: region label (0 = none)
    n_regions: int


def _neighbour_median(grid: np.ndarray, include_self: bool) -> np.ndarray:
    fp = np.ones((3, 3, 3), bool)
    if not include_self:
        fp[1, 1, 1] = False

    def med(v):
        v = v[~np.isnan(v)]
        return np.median(v) if len(v) else np.nan

    return ndimage.generic_filter(grid, med, footprint=fp, mode="constant", cval=np.nan)


def spatial_filter(prob: np.ndarray, cfg: FilterConfig = FilterConfig()) -> FilterResult:
    """``prob``: a lattice of probabilities with NaN where there is no candidate."""
    prob = np.asarray(prob, float)
    if prob.ndim != 3:
        raise ValueError(f"expected a 3-D candidate lattice, got shape {prob.shape}")
    present = ~np.isnan(prob)
    if np.any((prob[present] < 0) | (prob[present] > 1)):
        raise ValueError("probabilities must lie in [0, 1]")
    nb = _neighbour_median(prob, include_self=False)
    smoothed = _neighbour_median(prob, include_self=True)
    smoothed[~present] = np.nan
    isolated = present & np.isnan(nb)
    with np.errstate(invalid="ignore"):
        outlier = present & ~isolated & (np.abs(prob - nb) > cfg.max_jump)
        below = present & (prob < cfg.threshold)
        low = below & ~outlier & (smoothed < cfg.threshold)
    if not cfg.keep_isolated:
        low &= ~isolated
    labels, n = ndimage.label(low, structure=np.ones((3, 3, 3), bool))
    if n:
        sizes = ndimage.sum(low, labels, index=np.arange(1, n + 1))
        small = np.where(sizes < cfg.min_region)[0] + 1
        low &= ~np.isin(labels, small)
        labels, n = ndimage.label(low, structure=np.ones((3, 3, 3), bool))
    return FilterResult(low, outlier, below, smoothed, labels, int(n))
