"""Preprocessing, defined once: it travels inside the ONNX file's metadata, so that training
and scoring cannot disagree."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Preprocess", "check_batch"]


def check_batch(images) -> np.ndarray:
    """A batch (N, H, W, 3) of uint8 or float images in [0, 1]; raises ValueError otherwise."""
    a = np.asarray(images)
    if a.ndim == 3:
        raise ValueError(f"expected a batch (N, H, W, 3); got one image of shape {a.shape} — add a batch axis")
    if a.ndim != 4 or a.shape[-1] != 3:
        raise ValueError(f"expected images of shape (N, H, W, 3), got {a.shape}")
    if a.shape[0] == 0:
        raise ValueError("the batch is empty")
    if a.shape[1] < 8 or a.shape[2] < 8:
        raise ValueError(f"images of {a.shape[2]}x{a.shape[1]} are too small to score")
    if a.dtype == np.uint8:
        return a.astype(np.float32) / 255.0
    if a.dtype not in (np.float32, np.float64):
        raise ValueError(f"images must be uint8 or float32/float64 in [0, 1], got {a.dtype}")
    if not np.all(np.isfinite(a)):
        raise ValueError("images hold NaN or infinite values")
    if a.min() < -1e-3 or a.max() > 1 + 1e-3:
        raise ValueError(f"float images must lie in [0, 1], got [{a.min():.3f}, {a.max():.3f}]")
    return a.astype(np.float32)


@dataclass(frozen=True)
class Preprocess:
    size: tuple[int, int] = (128, 128)  #: (height, width) the network sees
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)

    def __call__(self, images) -> np.ndarray:
        """Validated batch -> float32 NCHW, resized and normalised.

        Resizing is Pillow's antialiased bilinear filter on 8-bit images (float renders are
        rounded to 8 bits first, as a saved render would be)."""
        from PIL import Image

        a = check_batch(images)
        h, w = self.size
        if a.shape[1:3] != (h, w):
            u8 = (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)
            a = np.stack([np.asarray(Image.fromarray(im).resize((w, h), Image.Resampling.BILINEAR)) for im in u8])
            a = a.astype(np.float32) / 255.0
        a = (a - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
        return np.ascontiguousarray(a.transpose(0, 3, 1, 2), dtype=np.float32)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "Preprocess":
        d = json.loads(text)
        return cls(tuple(d["size"]), tuple(d["mean"]), tuple(d["std"]))
