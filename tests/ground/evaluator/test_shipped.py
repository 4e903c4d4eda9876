"""The package's evaluators load (onnxruntime, no training): the paper's CNN scores a known good
NeRF render of a held-out scene above a known bad one (both from the data it was validated on,
the simulator's test scenes, never trained on: see ``tests/data/heldout_nerf_renders.json`` for
their PSNR/SSIM); the shipped evidence model, scoring a render beside its evidence, puts a
render that agrees with the cameras above one that does not."""

import json

import numpy as np
from PIL import Image

from flynerf.ground.evaluator import Scorer, default_model_path
from flynerf.ground.evaluator.evidence import Evidence, model_input
from flynerf.ground.evaluator.onnx_io import model_path

from ...conftest import REPO

DATA = REPO / "tests" / "data"


def test_paper_model_scores_good_above_bad():
    path = model_path("paper")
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


def test_shipped_evidence_model_believes_the_cameras():
    path = default_model_path()
    card = json.loads((path.parent / "model.json").read_text())
    from flynerf.sim.world import SPLITS

    assert card["kind"] == "evidence" and set(card["test_scenes"]) == set(SPLITS["test"])
    assert not set(card["train_scenes"]) & set(SPLITS["test"])
    s = Scorer(path)
    assert s.needs_evidence and path.stat().st_size <= 1e6
    meta = json.loads((DATA / "heldout_evidence.json").read_text())
    assert meta["good"]["label"] == 1 and meta["bad"]["label"] == 0
    load = lambda name: np.asarray(Image.open(DATA / name))  # noqa: E731
    rgb = np.stack([load(f"heldout_evidence_{k}_render.png")[..., :3] for k in ("good", "bad")])
    maps = np.stack([load(f"heldout_evidence_{k}_maps.png") for k in ("good", "bad")])
    p = s.score(model_input(rgb, maps))
    assert p[0] > 0.7 and p[0] > p[1] + 0.2, p
    # the same good render, its evidence saying no camera saw any of it: no longer believed
    unseen = Evidence(np.zeros(maps.shape[1:3]), np.zeros(maps.shape[1:3]), np.zeros(maps.shape[1:3], int),
                      maps[0, ..., 3] / 255).stack()
    assert s.score(model_input(rgb[:1], unseen[None]))[0] < p[0] - 0.2
    assert s.card["calibration"]["scenes"] and not set(s.card["calibration"]["scenes"]) & set(SPLITS["test"])


def test_bench_evaluator_prints_the_issue_keys(tmp_path, capsys):
    """``flynerf bench evaluator --data DIR --json`` on a held-out folder of the two renders above."""
    import shutil

    from flynerf.bench.evaluator import main

    meta = json.loads((DATA / "heldout_nerf_renders.json").read_text())
    (tmp_path / "renders").mkdir()
    (tmp_path / "rows").mkdir()
    for kind in ("good", "bad"):
        m = meta[kind]
        shutil.copy(DATA / f"heldout_nerf_{kind}.png", tmp_path / m["path"])
        row = {"path": m["path"], "scene": m["nerf"].split("-")[0], "nerf": m["nerf"], "psnr": m["psnr"],
               "ssim": m["ssim"], "label": m["label"]}
        (tmp_path / "rows" / f"{m['nerf']}.jsonl").write_text(json.dumps(row) + "\n")
    assert main(["--data", str(tmp_path), "--json", "--model", str(model_path("paper"))]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for k in ("accuracy", "roc_auc", "n_test", "n_test_scenes", "spearman_psnr", "scored_per_s", "params", "model_mb"):
        assert k in out, k
    assert out["n_test"] == 2 and out["accuracy"] == 1.0 and out["roc_auc"] == 1.0
    assert out["ci95_by_nerf"]["n_nerfs"] == 2 and out["ci95_by_nerf"]["roc_auc"] == [1.0, 1.0]
    # both renders lie far from the rule's thresholds: an estimate 1 dB / 0.03 off still labels them right
    assert [c["sigma_db"] for c in out["label_ceiling"]] == [0.5, 1.0, 2.0]
    assert out["label_ceiling"][1]["accuracy"] == 1.0


def test_bench_evaluator_judges_the_planned_nerfs_of_a_folder(tmp_path, capsys):
    """``--nerfs-per-scene N`` judges the held-out plan's N NeRFs a scene: the rows of other
    NeRFs in the folder are left out, and a larger N lists the NeRFs still to train."""
    import shutil

    import pytest

    from flynerf.bench.evaluator import heldout_plan, main
    from flynerf.ground.evaluator.dataset import pending

    model = tmp_path / "model"
    model.mkdir()
    shutil.copy(model_path("paper"), model / "evaluator.onnx")
    card = {**json.loads((model_path("paper").parent / "model.json").read_text()), "test_scenes": ["courtyard"]}
    (model / "model.json").write_text(json.dumps(card))
    one, two = heldout_plan(card, 1), heldout_plan(card, 2)
    assert len(one) == 1 and [v.name for v in two][:1] == [one[0].name] and len(two) == 2
    data = tmp_path / "data"
    (data / "renders").mkdir(parents=True)
    (data / "rows").mkdir()
    meta = json.loads((DATA / "heldout_nerf_renders.json").read_text())
    rows = []
    for kind in ("good", "bad"):
        m = meta[kind]
        shutil.copy(DATA / f"heldout_nerf_{kind}.png", data / m["path"])
        rows.append({"path": m["path"], "scene": "courtyard", "nerf": one[0].name, "psnr": m["psnr"],
                     "ssim": m["ssim"], "label": m["label"]})
    (data / "rows" / f"{one[0].name}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    # a NeRF of the scene outside the plan, scored wrong: every render of the folder would count it
    (data / "rows" / "courtyard-other.jsonl").write_text(json.dumps({**rows[0], "nerf": "courtyard-other", "label": 0}) + "\n")
    assert [v.name for v in pending(data, two)] == [two[1].name]
    assert main(["--data", str(data), "--json", "--model", str(model / "evaluator.onnx")]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["n_test"] == 3
    assert main(["--data", str(data), "--nerfs-per-scene", "1", "--json", "--model", str(model / "evaluator.onnx")]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["n_test"] == 2 and out["accuracy"] == 1.0 and out["ci95_by_nerf"]["n_nerfs"] == 1
    with pytest.raises(SystemExit, match="--nerfs-per-scene must be 1 or more, not 0"):
        main(["--data", str(data), "--nerfs-per-scene", "0", "--model", str(model / "evaluator.onnx")])
