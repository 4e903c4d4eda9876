"""Training that grows with a survey: a trainer started on the first frames takes the rest as
they come (the same scene frame, its grid and moments going on, new images' terms at zero) and
ends with its full step budget; a dataset that drops or reorders images, or has no declared
scene box, is refused."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from flynerf.ground.metrics import psnr
from flynerf.ground.nerf.data import load_dataset
from flynerf.ground.nerf.render import render_view
from flynerf.ground.nerf.trainer import Trainer

from .test_training import CFG


def _subset(src, dst, n, drop_box=False, reverse=False):
    shutil.copytree(src, dst)
    body = json.loads((dst / "transforms.json").read_text())
    body["frames"] = body["frames"][:n][::-1] if reverse else body["frames"][:n]
    if drop_box:
        body.pop("scene_bounds")
    (dst / "transforms.json").write_text(json.dumps(body))
    return load_dataset(dst, holdout_every=0)


def _heldout_psnr(tr, ds):
    return float(np.mean([psnr(render_view(tr.model, ds.cam2world[i], ds.intrinsics[i]).rgb, ds.images[i])
                          for i in range(18, 24)]))


def test_a_trainer_grows_with_its_frames_and_ends_near_one_trained_on_all(tiny_scene, tmp_path):
    torch.set_num_threads(2)
    cfg = dataclasses.replace(CFG, carve=False)
    half, full = _subset(tiny_scene, tmp_path / "a", 9), _subset(tiny_scene, tmp_path / "b", 18)
    test = load_dataset(tiny_scene, holdout_every=0)
    tr = Trainer(half, cfg, log=lambda m: None)
    tr.fit(steps=300, progress=False, should_stop=lambda: tr.step >= 120)
    before = tr.model.appearance.detach().clone()
    moments = tr.opt_grid.state_dict()["m_d"].clone()
    assert tr.grow(full) == 9 and tr.grow(full) == 0
    assert tr.model.appearance.shape[0] == 18 and torch.equal(tr.model.appearance[:9].detach(), before)
    assert torch.equal(tr.opt_grid.state_dict()["m_d"], moments)  # the grid's optimiser goes on
    assert len(tr.rays) == 18 * 48 * 36
    tr.fit(steps=300, progress=False)
    assert tr.step == 300
    whole = Trainer(full, cfg, log=lambda m: None)
    whole.fit(steps=300, progress=False)
    grown_db, whole_db = _heldout_psnr(tr, test), _heldout_psnr(whole, test)
    assert grown_db > whole_db - 1.5, (grown_db, whole_db)


def test_a_dataset_that_drops_reorders_or_has_no_box_is_refused(tiny_scene, tmp_path):
    cfg = dataclasses.replace(CFG, carve=False)
    tr = Trainer(_subset(tiny_scene, tmp_path / "a", 6), cfg, log=lambda m: None)
    with pytest.raises(ValueError, match="same order"):
        tr.grow(_subset(tiny_scene, tmp_path / "b", 8, reverse=True))
    with pytest.raises(ValueError, match="same order"):
        tr.grow(_subset(tiny_scene, tmp_path / "c", 4))
    with pytest.raises(ValueError, match="scene box"):
        tr.grow(_subset(tiny_scene, tmp_path / "d", 8, drop_box=True))


def test_images_that_came_late_are_drawn_until_they_have_their_share(tiny_scene, tmp_path):
    """Grown from 6 images to 18 after a third of the budget, the late twelve are behind their
    share of the whole budget's rays (1/18 each, what a run on all 18 would give them); drawn
    more from then on, they end nearer it."""
    cfg = dataclasses.replace(CFG, carve=False)
    full = _subset(tiny_scene, tmp_path / "b", 18)
    runs = {}
    for balance in (True, False):
        tr = Trainer(_subset(tiny_scene, tmp_path / f"a{balance}", 6), dataclasses.replace(cfg, balance_images=balance),
                     log=lambda m: None)
        tr.fit(steps=90, progress=False, should_stop=lambda: tr.step >= 30)
        tr.grow(full)
        tr.fit(steps=90, progress=False)
        runs[balance] = (tr.drawn / tr.drawn.sum()).numpy()
        assert tr.drawn.sum() == 90 * cfg.rays_per_step
    share = 1 / 18
    # drawn uniformly the late ones end at 60/90 of their share; with half of every step owed
    # to them, at about 5/6 (the first six keep half their rate: they are not dropped)
    assert runs[False][6:].mean() < 0.7 * share
    assert runs[True][6:].mean() > 0.8 * share and runs[True].min() > 0.75 * share


def test_a_run_that_never_grew_draws_as_if_it_could_not_balance(tiny_scene, tmp_path):
    cfg = dataclasses.replace(CFG, carve=False)
    ds = _subset(tiny_scene, tmp_path / "a", 9)
    weights = []
    for balance in (True, False):
        tr = Trainer(ds, dataclasses.replace(cfg, balance_images=balance), log=lambda m: None)
        tr.fit(steps=40, progress=False)
        weights.append(tr.model.field.density.detach().clone())
    assert torch.equal(weights[0], weights[1])


def test_a_held_level_waits_and_a_scaled_rate_moves_the_grid_less(tiny_scene, tmp_path):
    cfg = dataclasses.replace(CFG, carve=False)  # 24 vertices a side, 48 from 40% of the budget
    ds = _subset(tiny_scene, tmp_path / "a", 9)
    tr = Trainer(ds, cfg, log=lambda m: None)
    tr.max_level = 0
    tr.fit(steps=40, progress=False, should_stop=lambda: tr.step >= 30)
    assert tr.model.field.res == 24
    tr.max_level = None
    tr.fit(steps=40, progress=False)
    assert tr.model.field.res == 48
    moved = []
    for scale in (1.0, 0.25):
        tr = Trainer(ds, cfg, log=lambda m: None)
        start = tr.model.field.density.detach().clone()
        tr.lr_scale = scale
        tr.fit(steps=40, progress=False, should_stop=lambda: tr.step >= 1)
        moved.append(float((tr.model.field.density.detach() - start).abs().max()))
    assert moved[1] == pytest.approx(0.25 * moved[0], rel=0.05)
