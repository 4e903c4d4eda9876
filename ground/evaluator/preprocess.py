"""Preprocessing, defined once: it travels inside the ONNX file's metadata, so that training
and scoring cannot disagree."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Preprocess", "check_batch"]


def check_batch(images, channels: int = 3) -> np.ndarray:
    """A batch (N, H, W, ``channels``) of uint8 or float images in [0, 1]; raises ValueError otherwise."""
    a = np.asarray(images)
    if a.ndim == 3:
        raise ValueError(f"expected a batch (N, H, W, {channels}); got one image of shape {a.shape} — add a batch axis")
    if a.ndim != 4 or a.shape[-1] != channels:
        raise ValueError(f"expected images of shape (N, H, W, {channels}), got {a.shape}")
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
    mean: tuple[float, ...] = (0.5, 0.5, 0.5)
    std: tuple[float, ...] = (0.25, 0.25, 0.25)
    inputs: tuple[str, ...] = ("rgb",)
    """what each pixel holds: the render's colour ("rgb", three channels) and, for a model that
    takes evidence, the maps of :data:`~flynerf.ground.evaluator.evidence.CHANNELS`, one each"""

    def __post_init__(self):
        if len(self.mean) != self.channels or len(self.std) != self.channels:
            raise ValueError(f"inputs {self.inputs} are {self.channels} channels: need as many means and stds, "
                             f"got {len(self.mean)} and {len(self.std)}")

    @property
    def channels(self) -> int:
        return sum(3 if x == "rgb" else 1 for x in self.inputs)

    @property
    def needs_evidence(self) -> bool:
        return self.inputs != ("rgb",)

    def __call__(self, images) -> np.ndarray:
        """Validated batch (N, H, W, channels) -> float32 NCHW, resized and normalised.

        Resizing is Pillow's antialiased bilinear filter on 8-bit images (float renders are
        rounded to 8 bits first, as a saved render would be), one channel at a time."""
        from PIL import Image

        a = check_batch(images, self.channels)
        h, w = self.size
        if a.shape[1:3] != (h, w):
            u8 = (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)
            a = np.stack([np.stack([np.asarray(Image.fromarray(im[..., c]).resize((w, h), Image.Resampling.BILINEAR))
                                    for c in range(a.shape[-1])], -1) for im in u8])
            a = a.astype(np.float32) / 255.0
        a = (a - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
        return np.ascontiguousarray(a.transpose(0, 3, 1, 2), dtype=np.float32)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "Preprocess":
        d = json.loads(text)
        return cls(tuple(d["size"]), tuple(d["mean"]), tuple(d["std"]), tuple(d.get("inputs", ("rgb",))))
