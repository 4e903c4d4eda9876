"""Held-out evaluation of a model: render each view, compare with its image."""

from __future__ import annotations

import time

import numpy as np

from flynerf.ground.metrics import ViewMetrics, psnr, ssim

from .data import NerfDataset
from .model import NerfModel
from .render import render_view

__all__ = ["evaluate"]


def evaluate(model: NerfModel, ds: NerfDataset, idx=None) -> tuple[list[ViewMetrics], float]:
    """Per-view PSNR/SSIM over ``idx`` (default: the held-out views), and views rendered per second."""
    idx = ds.test_idx if idx is None else idx
    out, render_s = [], 0.0
    for i in idx:
        t = time.perf_counter()
        v = render_view(model, ds.cam2world[i], ds.intrinsics[i])
        render_s += time.perf_counter() - t
        out.append(ViewMetrics(ds.names[i], psnr(v.rgb, ds.images[i]), ssim(v.rgb, ds.images[i])))
    return out, (len(idx) / render_s if render_s > 0 else float("nan"))


def summary(views: list[ViewMetrics]) -> dict:
    return {"psnr": round(float(np.mean([v.psnr for v in views])), 3),
            "ssim": round(float(np.mean([v.ssim for v in views])), 4)}
