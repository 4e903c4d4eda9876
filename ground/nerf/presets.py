"""Settings by kind of capture: an object on a declared background, or a scene; open sky for an
upright capture without a box. The runs behind them: docs/experiments/nerf-presets.md."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .config import TrainConfig
from .data import NerfDataset

__all__ = ["apply_preset", "upright_z_up"]


def apply_preset(cfg: TrainConfig, ds: NerfDataset) -> TrainConfig:
    """``cfg`` with the settings of ``ds``'s kind of capture (unless ``cfg.preset`` is 'none'):

    * **object** (a declared background, carved): 1-voxel steps, no TV diffusion, the
      distortion loss at 0.01, anti-aliasing on;
    * **scene** (contracted): 2-voxel steps of a box given half the grid (the same length in
      the scene whatever ``inner_share``), TV diffusion against floaters, no distortion loss,
      no anti-aliasing;
    * **open sky** (``SamplerConfig.open_sky`` None): on, with the distortion loss at 0.01, for
      a scene without a declared box whose cameras stand upright in a z-up frame
      (:func:`upright_z_up`); off otherwise.

    Fields set in ``cfg`` (``tv_density``, ``tv_colour``, ``distortion``, ``antialias``,
    ``open_sky``) are kept. The runs behind each: docs/experiments/nerf-presets.md.
    """
    kind = cfg.preset
    if kind == "none":
        return cfg
    if kind == "auto":
        kind = "object" if ds.background is not None else "scene"
    step, tv_d, tv_c, dist = (1.0, 0.0, 0.0, 0.01) if kind == "object" else (2.0, 0.02, 0.005, 0.0)
    if kind == "scene" and ds.background is None:  # contracted: the step stays 2 voxels of a half-grid box
        step *= cfg.inner_share / 0.5
    aa = (kind == "object") if cfg.model.antialias is None else cfg.model.antialias
    sky = cfg.model.sampler.open_sky
    if sky is None:
        sky = bool(kind == "scene" and ds.background is None and ds.scene_box is None and upright_z_up(ds))
        if sky:
            dist = 0.01
    model = dataclasses.replace(cfg.model, sampler=dataclasses.replace(cfg.model.sampler, step_ratio=step, open_sky=sky),
                                antialias=aa)
    return dataclasses.replace(cfg, model=model, preset="none",
                               tv_density=tv_d if cfg.tv_density is None else cfg.tv_density,
                               tv_colour=tv_c if cfg.tv_colour is None else cfg.tv_colour,
                               distortion=dist if cfg.distortion is None else cfg.distortion)


def upright_z_up(ds: NerfDataset, max_tilt_deg: float = 30.0) -> bool:
    """Whether the training cameras' image-up directions agree, on average within
    ``max_tilt_deg`` of +z: a capture held upright (a phone walk, a drone's gimbal) in a
    frame whose z is up. Views looking straight down have no up of their own and do not count
    against it unless they are all there is."""
    c2w = ds.cam2world[ds.train_idx]
    up = -c2w[:, :3, 1]  # OpenCV: y points down the image
    level = np.abs(c2w[:, 2, 2]) < 0.9  # optical axis not near vertical
    if level.sum() < max(1, len(up) // 4):
        return False
    m = up[level].mean(0)
    n = float(np.linalg.norm(m))
    return bool(n > 0.8 and m[2] / n > math.cos(math.radians(max_tilt_deg)))
