"""Image-quality metrics used everywhere on the ground: PSNR, SSIM, per-view tables,
quantiles and CDFs. SSIM is scikit-image's (Gaussian window, sigma 1.5, as in Wang et al.)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["psnr", "ssim", "ViewMetrics", "quantiles", "cdf"]


def _check(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"images must both be (H, W, 3), got {pred.shape} and {gt.shape}")
    if not (np.all(np.isfinite(pred)) and np.all(np.isfinite(gt))):
        raise ValueError("images hold non-finite values")
    return pred, gt


def psnr(pred: np.ndarray, gt: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of images in [0, 1]."""
    pred, gt = _check(pred, gt)
    mse = float(np.mean((np.clip(pred, 0, 1) - gt) ** 2))
    return float("inf") if mse == 0 else -10.0 * np.log10(mse)


def ssim(pred: np.ndarray, gt: np.ndarray) -> float:
    """Structural similarity of images in [0, 1] (colour, Gaussian-weighted)."""
    from skimage.metrics import structural_similarity

    pred, gt = _check(pred, gt)
    return float(structural_similarity(np.clip(pred, 0, 1), gt, channel_axis=-1, data_range=1.0,
                                       gaussian_weights=True, sigma=1.5, use_sample_covariance=False))


@dataclass
class ViewMetrics:
    name: str
    psnr: float
    ssim: float


def quantiles(values, qs=(0.25, 0.1, 0.05)) -> dict[str, float]:
    """The paper's Table II quantiles (lower tail: the worst-rendered views)."""
    v = np.asarray(values, dtype=float)
    return {f"q{int(round(q * 100)):02d}": float(np.quantile(v, q)) for q in qs}


def cdf(values) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values and their empirical CDF (for the paper's Fig. 5)."""
    v = np.sort(np.asarray(values, dtype=float))
    return v, np.arange(1, len(v) + 1) / len(v)
