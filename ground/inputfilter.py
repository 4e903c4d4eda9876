"""Reject blurred or badly exposed frames before training (the paper's future work).

* **Blur**: the variance of the Laplacian of the grey image over the variance of the grey
  image itself (contrast-normalised: a dim, low-contrast view — a wall close up, in shade —
  is not "blurred" for having less contrast; measured on the demo's plan flight, the raw
  variance of the Laplacian rejected 3 such sharp frames of 16, this keeps them). Absolute
  values depend on the scene, so a frame is blurred when its sharpness is below
  ``min_sharpness_ratio`` times the median of the frames it is judged with (a relative test:
  a whole flight is never thrown away for being of a soft scene). The mission judges each
  frame twice, against its own flight and against the whole training set, and calls it
  blurred only when it fails both. Either test alone threw sharp frames away: a capture
  plan's flight is short and mixed (on courtyard seed 3, six close-ups of fine texture at 6.4
  against ten plain views at 0.2 to 1.8), and judged alone it lost five sharp plain views of
  16 (0.22 to 0.37, sharper than the survey's median, 0.26); judged with the survey alone, a
  plan that goes where the survey did not sees other things (tower_yard seed 1: low views of
  the tower's plain walls and the sky, 0.16 to 0.43, against the survey's 0.82 to 2.8, median
  1.42), and it lost 10 of its 16 frames, the random baseline 4 and farthest-point 7.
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


def filter_frames(images: list[np.ndarray], cfg: InputFilter = InputFilter(),
                  groups: list | None = None) -> tuple[list[bool], list[str]]:
    """Per frame: kept?, and the reason when not. With ``groups`` (a label per frame: its
    flight), a frame is blurred only when it is under the ratio of both its group's median
    sharpness and the median of all the frames."""
    stats = [frame_stats(im) for im in images]
    if groups is not None and len(groups) != len(stats):
        raise ValueError(f"groups needs a label per frame: {len(groups)} labels for {len(stats)} frames")
    sharp = np.array([s["sharpness"] for s in stats])
    med = float(np.median(sharp)) if stats else 0.0
    limit = np.full(len(stats), cfg.min_sharpness_ratio * med)
    if groups is not None:
        labels = np.array([str(g) for g in groups])
        for g in set(labels.tolist()):
            at = labels == g
            limit[at] = np.minimum(limit[at], cfg.min_sharpness_ratio * float(np.median(sharp[at])))
    keep, why = [], []
    for s, lim in zip(stats, limit):
        reason = ""
        if s["mean"] < cfg.min_mean:
            reason = "underexposed"
        elif s["mean"] > cfg.max_mean:
            reason = "overexposed"
        elif s["clipped"] > cfg.max_clipped:
            reason = "clipped"
        elif med > 0 and s["sharpness"] < lim:
            reason = "blurred"
        keep.append(not reason)
        why.append(reason)
    return keep, why
