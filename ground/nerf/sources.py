"""Dataset arguments: a folder in any supported format, or the name of a simulated scene.

A scene name renders (once, cached under ``$FLYNERF_CACHE`` or ``~/.cache/flynerf``) a dataset
of the simulated world: object scenes (``totem``) in Blender format — 100 training and 200
test views at 100x100, each pixel the mean of 4x4 samples (see :mod:`flynerf.sim.blender`) —
drone scenes in nerfstudio format from ``views`` poses spread over a sphere band around the
scene at ``size`` (every 8th held out), and ``phone:SCENE`` (``phone:monument``,
``phone:courtyard``) a handheld phone walk around it in instant-ngp format — 60 JPEGs at
240x180, distorted, auto-exposed, COLMAP-normalised poses (see :mod:`flynerf.sim.phone`).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

# The simulator (the ``[sim]`` extra) is imported only when a dataset names a simulated scene.

__all__ = ["resolve_dataset", "cache_dir"]


def cache_dir() -> Path:
    return Path(os.environ.get("FLYNERF_CACHE", Path.home() / ".cache" / "flynerf"))


def resolve_dataset(spec: str, views: int = 60, size: tuple[int, int] = (128, 96), seed: int = 0) -> Path:
    path = Path(spec)
    if path.exists():
        return path
    from flynerf.sim.world import get_scene
    from flynerf.sim.world.scenes import OBJECTS, scene_names

    if spec.startswith("phone:") and spec[6:] in scene_names() + list(OBJECTS):
        out = cache_dir() / "datasets" / f"{spec[6:]}-s{seed}-phone60-240"
        if not (out / "transforms.json").is_file():
            from flynerf.sim.phone import render_phone_dataset

            tmp = out.with_name(out.name + ".tmp")
            shutil.rmtree(tmp, ignore_errors=True)
            render_phone_dataset(get_scene(spec[6:], seed), tmp, seed=seed)
            tmp.rename(out)
        return out
    if spec not in OBJECTS and spec not in scene_names():
        raise FileNotFoundError(f"{spec!r} is neither a dataset folder nor a scene "
                                f"({', '.join(scene_names() + list(OBJECTS))}, or phone:SCENE)")
    scene = get_scene(spec, seed)
    if spec in OBJECTS:
        out = cache_dir() / "datasets" / f"{spec}-s{seed}-blender-100-ss4"
        if not (out / "transforms_test.json").is_file():
            from flynerf.sim.blender import render_blender_dataset

            tmp = out.with_name(out.name + ".tmp")
            shutil.rmtree(tmp, ignore_errors=True)
            render_blender_dataset(scene, tmp, 100, 100, 10, 200, seed=seed)
            tmp.rename(out)
        return out
    w, h = size
    out = cache_dir() / "datasets" / f"{spec}-s{seed}-sphere{views}-{w}x{h}"
    if not (out / "transforms.json").is_file():
        import math

        from flynerf.shared.messages import Intrinsics
        from flynerf.sim.dataset import eval_sphere_poses, render_dataset

        f = 0.5 * w / math.tan(math.radians(69.4) / 2)  # the D435i colour camera's field of view
        tmp = out.with_name(out.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        render_dataset(scene, eval_sphere_poses(scene, views, seed), tmp, Intrinsics(w, h, f, f, w / 2, h / 2))
        tmp.rename(out)
    return out
