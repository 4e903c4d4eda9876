"""The training settings of a NeRF: one frozen dataclass, its plain-JSON form, and its recipe
(what a NeRF is, less where and how fast it trains)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from flynerf.ground.settings import flatten

from .field import FieldConfig
from .model import ModelConfig
from .sampler import SamplerConfig

__all__ = ["RECIPE_SKIP", "TrainConfig", "config_from_dict", "config_to_dict", "recipe"]


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = ModelConfig()
    rays_per_step: int | None = None
    """rays a step; None = sized from the device (:func:`rays_per_step_for`: 4096 on a CPU)"""
    lr_grid: float = 3.0
    """learning rate of the density grid"""
    lr_colour: float = 1.0
    """learning rate of the SH colour grid"""
    lr_final_ratio: float = 0.1
    """the grid learning rate decays exponentially to this fraction over the budget"""
    tv_density: float | None = None
    """total-variation diffusion step on the touched density vertices, in [0, 1/6) (0 = off,
    None = by preset: 0.02 for scenes, against floaters; off for objects)"""
    tv_colour: float | None = None
    """the same on the touched colour vertices (None = by preset: 0.005 for scenes, off for objects)"""
    distortion: float | None = None
    """weight of the distortion loss (mip-NeRF 360's; :func:`.volume.distortion`, distances in
    normalised units, inside the box of interest); 0 = off, None = by preset (see
    :func:`apply_preset`: 0.01 for objects, off for scenes)"""
    lr_small: float = 0.01
    """learning rate of the environment map and appearance terms"""
    lr_pose: float = 5e-4
    """learning rate of the cameras' corrections (``model.pose_refine``), decayed as the grid's"""
    pose_refine_from: float = 0.2
    """the share of the budget trained before the cameras' corrections learn: a field still
    far from the scene pulls them anywhere (docs/experiments/pose-refinement.md)"""
    inner_share: float = 0.5
    """unbounded scenes: the share of the grid's vertices, along each axis, given to the box
    of interest; the contracted world beyond it gets the rest (:class:`.model.SceneNorm`)"""
    antialias_warmup: float = 0.3
    """where ``model.antialias_rays`` is 8 (the default), the share of the budget trained with 4
    sub-pixel rays first (0: eight from the start): eight lift a long budget, four train its
    first minutes faster (docs/experiments/nerf-headroom.md)"""
    occupancy_every: int = 16
    carve: bool = True
    """carve empty space where views see the declared background (only if one is declared)"""
    carve_min_views: int = 2
    appearance_reg: float = 0.1
    """weight of the squared per-image colour transforms (centred; see :mod:`.model`): weak, they
    absorb the field's errors; strong, a real camera's exposure (docs/experiments/nerf-presets.md)"""
    balance_images: bool = True
    """when some training images have had fewer rays than their share (images added by
    :meth:`.trainer.Trainer.grow`), each step draws the late ones more, spreading what they
    are owed over the steps left, so that every image ends the budget with about its share
    (docs/experiments/train-during-survey.md); a run that never grew draws as before"""
    seed: int = 0
    """the rays drawn and the sample jitter. On a CPU the same seed, data and step budget train
    the same model, bit for bit, on a machine with the same thread count
    (``test_the_same_seed_and_steps_train_the_same_model``); a time budget does not (the
    steps it buys vary with the machine's load)"""
    device: str = "cpu"
    """'cpu', 'cuda' or 'cuda:N' (the torch backend runs there; the numba kernels are CPU-only)"""
    mixed_precision: bool | None = None
    """autocast the forward pass to bfloat16 (None = on CUDA only). The grid tables, their Adam
    moments and the compositing sums stay float32 / float64: what autocast changes in this
    MLP-free engine is the per-sample arithmetic it covers (SH products, appearance
    transforms); measured on CPU for correctness only — no GPU has run it yet"""
    preset: str = "auto"
    """'auto': the object preset for datasets that declare a background, else 'scene';
    'object' / 'scene' force one; 'none' uses these fields as they are"""

    def __post_init__(self):
        if not 0.0 < self.inner_share < 1.0:
            raise ValueError(f"inner_share must lie strictly between 0 and 1 (a share of the grid), got {self.inner_share!r}")
        if self.rays_per_step is not None and self.rays_per_step < 1:
            raise ValueError(f"rays_per_step must be at least 1, got {self.rays_per_step}")
        if self.distortion is not None and not self.distortion >= 0:
            raise ValueError(f"distortion must be >= 0 (0: off), got {self.distortion}")
        for name in ("tv_density", "tv_colour"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v < 1 / 6:
                raise ValueError(f"{name} must lie in [0, 1/6) (a diffusion step; 0: off), got {v!r}")
        if not 0.0 <= self.antialias_warmup < 1.0:
            raise ValueError(f"antialias_warmup must lie in [0, 1) (a share of the budget), "
                             f"got {self.antialias_warmup!r}")
        if self.preset not in ("auto", "object", "scene", "none"):
            raise ValueError(f"preset must be auto, object, scene or none, got {self.preset!r}")


#: what says where and how fast a NeRF trains, not what it is
RECIPE_SKIP = ("seed", "device", "rays_per_step", "mixed_precision", "model.field.backend", "balance_images")


def recipe(cfg: TrainConfig) -> dict:
    """A NeRF recipe as dotted paths (``model.sky_profile``: :func:`flynerf.ground.settings.flatten`),
    less :data:`RECIPE_SKIP`: what an evaluator's card records and a mission compares with."""
    return {k: v for k, v in flatten(cfg).items() if k not in RECIPE_SKIP}


def config_to_dict(cfg: TrainConfig) -> dict:
    """``cfg`` as plain JSON data (a run folder's ``config.json`` holds it)."""
    return dataclasses.asdict(cfg)


def config_from_dict(d: dict) -> TrainConfig:
    """The :class:`TrainConfig` that :func:`config_to_dict` wrote."""
    m = d["model"]
    f = FieldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in m["field"].items()})
    # (a run written before every run recorded its sub-pixel rays rendered with four)
    model = ModelConfig(field=f, sampler=SamplerConfig(**m["sampler"]),
                        **{"antialias_rays": 4, **{k: v for k, v in m.items() if k not in ("field", "sampler")}})
    rest = {k: v for k, v in d.items() if k != "model"}
    rest.setdefault("antialias_warmup", 0.0)  # a run written before the warm-up trained its rays from the start
    return TrainConfig(model=model, **rest)
