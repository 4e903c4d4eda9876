"""Reject blurred or badly exposed frames before training (the paper's future work).

* **Blur**: the variance of the Laplacian of the grey image over the variance of the grey
  image itself (contrast-normalised: a dim, low-contrast view — a wall close up, in shade —
  is not "blurred" for having less contrast; measured on the demo's plan flight, the raw
  variance of the Laplacian rejected 3 such sharp frames of 16, this keeps them). Absolute
  values depend on the scene, so a frame is blurred when its sharpness is below
  ``min_sharpness_ratio`` times the median of the frames it is judged with (a relative test:
  a whole flight is never thrown away for being of a soft scene). The mission judges a
  training set's frames together, every flight at once: a capture plan's flight is short and
  mixed (on courtyard seed 3, six close-ups of fine texture at 6.4 against ten plain views at
  0.2 to 1.8), and judged alone it lost five sharp plain views of 16 (0.22 to 0.37, sharper
  than the survey's median, 0.26) as "blurred".
* **Exposure**: the mean grey level outside ``[min_mean, max_mean]``, or more than
  ``max_clipped`` of the pixels at 0 or 255.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["InputFilter", "frame_stats", "filter_frames"]


@dataclass(frozen=True)
class InputFilter:
    min_sharpness_ratio: float = 0.25
    min_mean: float = 0.08
    max_mean: float = 0.92
    max_clipped: float = 0.25


def frame_stats(rgb: np.ndarray) -> dict:
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got {a.shape}")
    grey = (a.astype(np.float32) / (255.0 if a.dtype == np.uint8 else 1.0)) @ np.float32([0.299, 0.587, 0.114])
    u8 = np.round(grey * 255)
    return {"sharpness": float(ndimage.laplace(grey).var() / max(float(grey.var()), 1e-8)), "mean": float(grey.mean()),
            "clipped": float(np.mean((u8 <= 0) | (u8 >= 255)))}


def filter_frames(images: list[np.ndarray], cfg: InputFilter = InputFilter()) -> tuple[list[bool], list[str]]:
    """Per frame: kept?, and the reason when not."""
    stats = [frame_stats(im) for im in images]
    med = float(np.median([s["sharpness"] for s in stats])) if stats else 0.0
    keep, why = [], []
    for s in stats:
        reason = ""
        if s["mean"] < cfg.min_mean:
            reason = "underexposed"
        elif s["mean"] > cfg.max_mean:
            reason = "overexposed"
        elif s["clipped"] > cfg.max_clipped:
            reason = "clipped"
        elif med > 0 and s["sharpness"] < cfg.min_sharpness_ratio * med:
            reason = "blurred"
        keep.append(not reason)
        why.append(reason)
    return keep, why
