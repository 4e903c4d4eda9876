"""Blender-format (NeRF-synthetic) datasets of an object scene: RGBA PNGs on a transparent
background, ``transforms_{train,val,test}.json`` with ``camera_angle_x``, cameras on a sphere
looking at the object — the layout of the original NeRF synthetic scenes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

from .world import Scene, get_scene, render

__all__ = ["render_blender_dataset"]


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
                           progress=None) -> Path:
    from PIL import Image

    scene = get_scene(scene) if isinstance(scene, str) else scene
    f = 0.5 * size / math.tan(0.5 * fov_x_rad)
    intr = Intrinsics(size, size, f, f, size / 2, size / 2)
    rng = np.random.default_rng(seed)
    out = Path(out)
    done, total = 0, n_train + n_val + n_test
    for split, n in (("train", n_train), ("val", n_val), ("test", n_test)):
        (out / split).mkdir(parents=True, exist_ok=True)
        frames = []
        for i, c2w in enumerate(_sphere_cams(n, radius, rng, upper_only=True)):
            r = render(scene, c2w, intr)
            rgba = np.concatenate([r.rgb, r.alpha[..., None]], -1)
            Image.fromarray((rgba * 255 + 0.5).astype(np.uint8), "RGBA").save(out / split / f"r_{i}.png")
            frames.append({"file_path": f"./{split}/r_{i}",
                           "transform_matrix": geometry.opengl_from_opencv_c2w(c2w).tolist()})
            done += 1
            if progress is not None:
                progress(done, total)
        (out / f"transforms_{split}.json").write_text(json.dumps({"camera_angle_x": fov_x_rad, "frames": frames}, indent=1))
    return out
