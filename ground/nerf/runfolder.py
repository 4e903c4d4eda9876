"""Run folders: ``config.json`` (plain JSON: the training settings, the scene normalisation,
where the run is) and ``checkpoint.pt`` (tensors only, loaded with ``weights_only=True``): the
whole training state, so that a resumed run is the run it continues."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import torch

from .config import TrainConfig, config_from_dict, config_to_dict
from .data import NerfDataset
from .device import resolve_device
from .model import NerfModel, SceneNorm
from .trainer import Trainer

__all__ = ["PER_IMAGE", "load_run", "resume", "save_run", "warm_start"]


#: the learned tensors that belong to one training image each (a warm start maps them by image name)
PER_IMAGE = ("appearance", "pose_delta")


def _learned(m: NerfModel) -> dict:
    """Every learned tensor of a model, by its name in a checkpoint (the far ground: a list)."""
    return {"density": m.field.density, "colour": m.field.colour, "env": m.env, "sky": m.sky,
            "ground": list(m.ground), "appearance": m.appearance, "pose_delta": m.pose_delta}


def _load_learned(m: NerfModel, state: dict, reshaped_ok: tuple[str, ...] = ()) -> None:
    """Copy ``state``'s tensors into ``m`` (on its device). A tensor a run saved before it existed
    (the sky profile, the far ground) keeps the model's initial values, and so does one named in
    ``reshaped_ok`` whose shape changed (a warm start with another sky profile); any other
    shape mismatch is an error."""
    with torch.no_grad():
        for k, dst in _learned(m).items():
            src = state.get(k)
            if src is None:
                continue
            for d, t in zip(dst if isinstance(dst, list) else [dst], src if isinstance(src, list) else [src]):
                if d.shape != t.shape:
                    if k in reshaped_ok:
                        continue
                    raise ValueError(f"checkpoint tensor {k} has shape {tuple(t.shape)}, the model's is {tuple(d.shape)}")
                d.data = t.detach().to(d.device, copy=True)


def save_run(run: Path, tr: Trainer) -> None:
    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    m = tr.model
    state = {k: [t.detach().cpu() for t in v] if isinstance(v, list) else v.detach().cpu()
             for k, v in _learned(m).items()}  # on the CPU: a checkpoint loads on any device
    state["occupancy"] = m.occupancy.occ.cpu()
    if m.occupancy.carved is not None:
        state["carved_cells"] = m.occupancy.carved.cpu()
    if tr.carved_vertices is not None:
        state["carved_vertices"] = tr.carved_vertices.cpu()
    # what makes a resumed run the run it continues: the optimisers' moments and the ray sampler's state
    state["optim"] = {"grid": tr.opt_grid.state_dict(), "small": tr.opt_small.state_dict(),
                      "pose": tr.opt_pose.state_dict()}
    state["rng"] = {"sampler": tr.gen.get_state(), "torch": torch.get_rng_state()}
    state["drawn"] = tr.drawn.clone()
    tmp = run / ".checkpoint.pt.tmp"
    torch.save(state, tmp)
    os.replace(tmp, run / "checkpoint.pt")
    body = {
        "format": "flynerf-grid-nerf/1",
        "train": config_to_dict(tr.cfg),
        "norm": tr.norm.to_dict(),
        "res": m.field.res,
        "level": tr.level,
        "step": tr.step,
        "decay_from": tr.decay_from,
        "elapsed_s": tr.elapsed_s,
        "n_images": len(tr.ds.train_idx),
        "images": [tr.ds.names[i] for i in tr.ds.train_idx] if tr.ds.names else [],
        "background": None if tr.ds.background is None else [float(x) for x in tr.ds.background],
        "appearance": m.cfg.appearance,
        "dataset": str(tr.ds.root),
        "load": tr.ds.load_args,
    }
    tmp = run / ".config.json.tmp"
    tmp.write_text(json.dumps(body, indent=1))
    os.replace(tmp, run / "config.json")


def load_run(run: Path, device: str = "cpu") -> tuple[NerfModel, dict]:
    """The trained model of a run folder (for rendering and export), on ``device``, and its config."""
    run = Path(run)
    if not (run / "config.json").is_file() or not (run / "checkpoint.pt").is_file():
        raise FileNotFoundError(f"{run} is not a training run (no config.json / checkpoint.pt)")
    body = json.loads((run / "config.json").read_text())
    if body.get("format") != "flynerf-grid-nerf/1":
        raise ValueError(f"{run}/config.json: unknown format {body.get('format')!r}")
    cfg = config_from_dict(body["train"])
    mcfg = dataclasses.replace(cfg.model, appearance=body["appearance"])
    dev = resolve_device(device)
    state = torch.load(run / "checkpoint.pt", weights_only=True, map_location="cpu")
    bg = None if body["background"] is None else np.asarray(body["background"], np.float32)
    model = NerfModel(mcfg, SceneNorm.from_dict(body["norm"]), body["n_images"], bg, res=body["res"], device=dev)
    _load_learned(model, state)
    model.occupancy.occ = state["occupancy"]
    model.occupancy.carved = state.get("carved_cells")
    model.occupancy.to(dev)
    return model, body


def resume(run: Path, ds: NerfDataset, log=None, device: str | None = None) -> Trainer:
    """A trainer that continues the run in ``run`` on ``ds`` (the same dataset), on the device
    it was trained on unless ``device`` is given (checkpoints are device-free)."""
    body = json.loads((Path(run) / "config.json").read_text())
    cfg = config_from_dict(body["train"])
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    if body["n_images"] != len(ds.train_idx):
        raise ValueError(f"{run} was trained on {body['n_images']} images, this dataset has {len(ds.train_idx)}")
    tr = Trainer(ds, cfg, SceneNorm.from_dict(body["norm"]), log=log)
    if tr.model.field.res != body["res"]:
        tr.model.field.upsample(body["res"])
    state = torch.load(Path(run) / "checkpoint.pt", weights_only=True, map_location="cpu")
    _load_learned(tr.model, state)
    occ = type(tr.model.occupancy)(tr.model.field.res, tr.model.field.bound, tr.device)
    occ.occ, occ.carved = state["occupancy"], state.get("carved_cells")
    occ.to(tr.device)
    tr.model.occupancy = occ
    tr.carved_vertices = state.get("carved_vertices")
    tr.level, tr.step, tr.elapsed_s = body["level"], body["step"], body["elapsed_s"]
    tr.decay_from = int(body.get("decay_from", 0))
    tr._make_optim()
    if "optim" in state:
        tr.opt_grid.load_state_dict(state["optim"]["grid"])
        tr.opt_small.load_state_dict(state["optim"]["small"])
        tr.opt_pose.load_state_dict(state["optim"]["pose"])
        tr.gen.set_state(state["rng"]["sampler"])
        torch.set_rng_state(state["rng"]["torch"])
        if "drawn" in state:
            tr.drawn = state["drawn"].clone()
    else:
        tr.log(f"{run}: saved without optimiser state (before 2026-12-22): fresh moments, the sampler seeded again")
    return tr


def warm_start(run: Path, ds: NerfDataset, cfg: TrainConfig | None = None, log=None,
               keep_image_terms: bool = True, device: str | None = None) -> Trainer:
    """A trainer on a *new* dataset (say, the survey plus extra images) that starts from the
    field of ``run``: same scene box and grid, fresh optimisers and budget. An image the run
    was trained on (same ``file_path``) keeps its per-image terms (appearance, pose
    refinement) with ``keep_image_terms``; the others start at zero (as every image does for a
    run saved before image names were recorded). (docs/experiments/nerf-presets.md)."""
    body = json.loads((Path(run) / "config.json").read_text())
    cfg = cfg or config_from_dict(body["train"])
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    tr = Trainer(ds, cfg, SceneNorm.from_dict(body["norm"]), log=log)
    model, _ = load_run(run, str(tr.device))
    if tr.model.field.res != body["res"]:
        tr.model.field.upsample(body["res"])
    old = {name: j for j, name in enumerate(body.get("images", []))}
    _load_learned(tr.model, {k: v for k, v in _learned(model).items() if k not in PER_IMAGE}, reshaped_ok=("sky",))
    with torch.no_grad():
        for j, i in enumerate(ds.train_idx):
            k = old.get(ds.names[i]) if ds.names and keep_image_terms else None
            if k is not None:
                tr.model.appearance.data[j] = model.appearance.data[k]
                tr.model.pose_delta.data[j] = model.pose_delta.data[k]
    tr.model.occupancy = model.occupancy
    sched = tr.model.cfg.field.res_schedule
    tr.level = sched.index(body["res"]) if body["res"] in sched else len(sched) - 1  # the schedule goes on from here
    tr._make_optim()
    return tr
