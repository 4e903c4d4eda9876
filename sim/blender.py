"""Blender-format (NeRF-synthetic) datasets of an object scene: RGBA PNGs on a transparent
background, ``transforms_{train,val,test}.json`` with ``camera_angle_x``, cameras on a sphere
looking at the object — the layout of the original NeRF synthetic scenes.

Each pixel is the box-filtered mean of ``supersample`` x ``supersample`` sub-pixel renders (RGB
averaged with alpha as weight, alpha averaged), as a path tracer's many samples per pixel make
the original scenes: a camera integrates its pixel's footprint, at silhouettes and inside
textures alike. One sample per pixel (``supersample=1``, the simulator's own edge
anti-aliasing only) differs from that by 30.8 dB PSNR on the totem's test views (8 views,
against a 4x4 render) — a quantised, view-dependent pattern no consistent 3D model
reproduces, and not what a real Blender-format dataset holds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

from .world import Scene, get_scene, render

__all__ = ["render_blender_dataset"]


def _box_down(rgb: np.ndarray, alpha: np.ndarray, k: int) -> np.ndarray:
    """(H*k, W*k) RGB + alpha -> (H, W, 4) straight-alpha RGBA, each pixel the mean of its k x k
    block: alpha is the covered fraction, RGB the mean colour of what covers it."""
    h, w = alpha.shape[0] // k, alpha.shape[1] // k
    a = alpha.reshape(h, k, w, k).mean((1, 3))
    pre = (rgb * alpha[..., None]).reshape(h, k, w, k, 3).mean((1, 3))
    c = np.where(a[..., None] > 0, pre / np.maximum(a[..., None], 1e-8), 0.0)
    return np.concatenate([np.clip(c, 0, 1), a[..., None]], -1).astype(np.float32)


def _sphere_cams(n: int, radius: float, rng: np.random.Generator, upper_only: bool) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        z = rng.uniform(0.05 if upper_only else -0.6, 0.95)
        a = rng.uniform(0, 2 * np.pi)
        r = math.sqrt(1 - z * z)
        eye = radius * np.array([r * np.cos(a), r * np.sin(a), z])
        out.append(geometry.look_at_cam2world(eye, [0.0, 0.0, 0.0]))
    return out


def render_blender_dataset(scene: Scene | str, out: Path, size: int = 100, n_train: int = 100, n_val: int = 10,
                           n_test: int = 200, radius: float = 4.0, fov_x_rad: float = 0.6911, seed: int = 0,
                           progress=None, supersample: int = 4) -> Path:
    from PIL import Image

    scene = get_scene(scene) if isinstance(scene, str) else scene
    if supersample < 1:
        raise ValueError(f"supersample must be at least 1, got {supersample}")
    big = size * supersample
    f = 0.5 * big / math.tan(0.5 * fov_x_rad)
    intr = Intrinsics(big, big, f, f, big / 2, big / 2)
    rng = np.random.default_rng(seed)
    out = Path(out)
    done, total = 0, n_train + n_val + n_test
    for split, n in (("train", n_train), ("val", n_val), ("test", n_test)):
        (out / split).mkdir(parents=True, exist_ok=True)
        frames = []
        for i, c2w in enumerate(_sphere_cams(n, radius, rng, upper_only=True)):
            r = render(scene, c2w, intr)
            rgba = _box_down(r.rgb, r.alpha, supersample)
            Image.fromarray((rgba * 255 + 0.5).astype(np.uint8), "RGBA").save(out / split / f"r_{i}.png")
            frames.append({"file_path": f"./{split}/r_{i}",
                           "transform_matrix": geometry.opengl_from_opencv_c2w(c2w).tolist()})
            done += 1
            if progress is not None:
                progress(done, total)
        (out / f"transforms_{split}.json").write_text(json.dumps({"camera_angle_x": fov_x_rad, "frames": frames}, indent=1))
    return out
