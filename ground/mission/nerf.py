"""The mission's NeRFs: the training recipe its configuration gives, one training run, and
where that recipe differs from the one the evaluator learned from."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from flynerf.ground.nerf.data import load_dataset
from flynerf.ground.nerf.trainer import TrainConfig, Trainer, resume, warm_start, with_grid_res, with_open_sky

from .config import MissionConfig

__all__ = ["sky_cells", "train_config", "train_run", "evaluator_notes"]


def sky_cells(cfg: MissionConfig, open_sky: bool) -> int:
    """The sky profile's cells of the mission's NeRFs: ``nerf_sky_profile`` with the open sky, none without."""
    return cfg.nerf_sky_profile if open_sky else 0


def train_config(cfg: MissionConfig, open_sky: bool) -> TrainConfig:
    """The NeRF recipe every arm of a mission trains with (``open_sky``: it has a region of interest)."""
    tc = with_open_sky(TrainConfig(seed=cfg.seed, device=cfg.device, inner_share=cfg.nerf_inner_share),
                       open_sky, cfg.horizon_margin_deg, cfg.far_ground_m)
    tc = with_grid_res(tc, cfg.nerf_res)
    return dataclasses.replace(tc, model=dataclasses.replace(tc.model, sky_profile=sky_cells(cfg, open_sky)))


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


def evaluator_notes(cfg: MissionConfig, open_sky: bool, has_roi: bool, sky: float | None, ground: float | None,
                    share: float | None, profile: int | None = None) -> list[str]:
    """Where the renders the evaluator learned from (its card's open-sky margin, far ground,
    box share and sky profile; None: none, mixed or not known) differ from those of a mission
    with ``cfg`` whose NeRFs have the open sky or not (``open_sky``): one line each, with the
    setting that would render what it learned."""
    out = []
    if (sky is not None) != open_sky:
        out.append(f"the evaluator learned from renders {'with' if sky is not None else 'without'} the open sky, "
                   f"this mission's NeRF has it {'on' if open_sky else 'off'}"
                   + (" (--set open_sky=true renders what it learned)" if sky is not None and has_roi else
                      " (--set open_sky=false renders what it learned)" if sky is None else ""))
    mine = cfg.far_ground_m if np.isfinite(cfg.far_ground_m) else None
    if sky is not None and open_sky and ground != mine:
        say_m = lambda m: "off" if m is None else f"at {m:g} m"  # noqa: E731
        out.append(f"the evaluator learned from renders with the far ground {say_m(ground)}, this mission's is {say_m(mine)}")
    if share is not None and abs(share - cfg.nerf_inner_share) > 1e-9:
        out.append(f"the evaluator learned from NeRFs whose box of interest took {share:g} of the grid, this mission's "
                   f"takes {cfg.nerf_inner_share:g} (--set nerf_inner_share={share:g} renders what it learned)")
    mine = sky_cells(cfg, open_sky)
    if profile is not None and sky is not None and open_sky and profile != mine:
        say_p = lambda n: f"a sky profile of {n} cells" if n else "no sky profile"  # noqa: E731
        out.append(f"the evaluator learned from NeRFs with {say_p(profile)}, this mission's have {say_p(mine)} "
                   f"(--set nerf_sky_profile={profile} renders what it learned)")
    return out
