"""The mission's NeRFs: the training recipe its configuration gives, one training run, and
where that recipe differs from the one the evaluator learned from."""

from __future__ import annotations

from pathlib import Path
from typing import Callable


from flynerf.ground.nerf.data import load_dataset
from flynerf.ground.nerf.config import RECIPE_SKIP, TrainConfig, recipe
from flynerf.ground.nerf.runfolder import resume, warm_start
from flynerf.ground.nerf.trainer import Trainer
from flynerf.ground.settings import config_diff, replaced

from .config import MissionConfig

__all__ = ["train_config", "recipe", "train_run", "evaluator_notes"]
#: what the open sky holds: nothing where it is off
_SKY = ("model.sampler.horizon_margin_deg", "model.sampler.sky_from_horizon", "model.sampler.far_ground_m",
        "model.sampler.ground_z_m", "model.sky_profile")
#: what the anti-aliasing holds: nothing where it is off (None: the preset's, off for a scene)
_AA = ("model.antialias_rays", "model.antialias_contrast", "antialias_warmup")
#: what the cameras' refinement holds: nothing where it is off
_POSE = ("lr_pose", "pose_refine_from")


def train_config(cfg: MissionConfig, open_sky: bool) -> TrainConfig:
    """The NeRF recipe every arm of a mission trains with: ``cfg.nerf`` with the mission's seed,
    its open sky and sky profile off unless ``open_sky`` (the mission has a region of interest)."""
    tc = replaced(cfg.nerf, {"seed": cfg.seed})
    if not open_sky:
        tc = replaced(tc, {"model": {"sky_profile": 0, "sampler": {"open_sky": False}}})
    return tc


def train_run(run: Path, data: Path, tc: TrainConfig, seconds: float | None = None, steps: int | None = None,
              warm_from: Path | None = None, should_stop: Callable[[], bool] = lambda: False,
              say: Callable[[str], None] = print) -> tuple[dict, int]:
    """Train run folder ``run`` on the dataset ``data`` for ``steps`` steps or ``seconds``,
    whichever budget is used first (either may be None, not both): from the run's own
    checkpoint when it has one (a station killed mid-training), else from ``warm_from``'s
    model, else from scratch. Returns the trainer's summary and the images trained on."""
    ds = load_dataset(data, holdout_every=0)
    if (run / "config.json").is_file():
        tr = resume(run, ds, log=lambda m: None, device=tc.device)
        say(f"  resuming {run.name} at step {tr.step} ({tr.elapsed_s:.0f} s done)")
    elif warm_from:
        tr = warm_start(warm_from, ds, log=lambda m: None, device=tc.device)
    else:
        tr = Trainer(ds, tc, log=lambda m: None)
    info = tr.fit(seconds=seconds, steps=steps, progress=False, checkpoint_dir=run, checkpoint_every_s=30,
                  should_stop=should_stop)
    return info, len(ds.train_idx)


def evaluator_notes(mine: dict, theirs: dict | None, has_roi: bool) -> list[str]:
    """Where the recipe of the NeRFs the evaluator learned from (``theirs``, its card's; None: not
    known or mixed) differs from this mission's (``mine``): one line each, with the setting that
    would render what it learned. What the open sky, the anti-aliasing and the cameras'
    refinement hold is compared only where both have them (a mission's scenes are not
    anti-aliased: ``antialias`` None)."""
    if theirs is None:
        return []
    skip = RECIPE_SKIP + (_SKY if not (mine.get("model.sampler.open_sky") and theirs.get("model.sampler.open_sky")) else ())
    skip += _AA if not (mine.get("model.antialias") and theirs.get("model.antialias")) else ()
    skip += _POSE if not (mine.get("model.pose_refine") and theirs.get("model.pose_refine")) else ()
    out = []
    for path, a, b in config_diff(theirs, mine, skip):
        hint = f"--set nerf.{path}={'none' if a is None else ','.join(map(str, a)) if isinstance(a, list) else a}"
        if path == "model.sampler.open_sky" and not has_roi:
            hint += ", with a region of interest"
        out.append(f"the evaluator learned from NeRFs with nerf.{path}={a}, this mission's have {b} ({hint} renders what it learned)")
    return out
