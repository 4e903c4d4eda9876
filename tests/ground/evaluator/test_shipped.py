"""The shipped evaluator loads (onnxruntime, no training) and scores a known good NeRF render
of a held-out scene above a known bad one (both from the data it was validated on, the
simulator's test scenes, never trained on: see ``tests/data/heldout_nerf_renders.json`` for
their PSNR/SSIM)."""

import json

import numpy as np
from PIL import Image

from flynerf.ground.evaluator import Scorer, default_model_path

from ...conftest import REPO

DATA = REPO / "tests" / "data"


def test_shipped_model_scores_good_above_bad():
    path = default_model_path()
    assert path.stat().st_size <= 20e6
    card = json.loads((path.parent / "model.json").read_text())
    from flynerf.sim.world import SPLITS

    assert (path.parent / "MODEL_CARD.md").is_file() and set(card["test_scenes"]) == set(SPLITS["test"])
    assert not set(card["train_scenes"]) & set(SPLITS["test"])
    meta = json.loads((DATA / "heldout_nerf_renders.json").read_text())
    assert meta["good"]["label"] == 1 and meta["bad"]["label"] == 0
    good = np.asarray(Image.open(DATA / "heldout_nerf_good.png").convert("RGB"))
    bad = np.asarray(Image.open(DATA / "heldout_nerf_bad.png").convert("RGB"))
    dark = (good * 0.35).astype(np.uint8)  # the good render, badly exposed
    s = Scorer(path).score(np.stack([good, bad, dark]))
    assert s[0] > 0.7 > s[1] and s[0] > s[2], s
