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
