import dataclasses
import json

import numpy as np
import pytest

from flynerf.ground.evaluator.dataset import (NerfVariant, _poses, add_truth_rows, balanced, generate, load_rows,
                                              plan_coverage_variants, plan_heldout_variants, plan_restyled_variants,
                                              plan_variants)


def test_variants_only_from_training_scenes():
    with pytest.raises(ValueError, match="only use train scenes"):
        plan_variants(["arch_plaza", "courtyard"], 4)
    vs = plan_variants(["arch_plaza", "rubble"], 6, seed=1)
    assert vs == plan_variants(["arch_plaza", "rubble"], 6, seed=1)  # seeded
    assert {v.scene for v in vs} == {"arch_plaza", "rubble"}
    assert len({v.name for v in vs}) == 6


def test_heldout_variants_only_from_test_scenes():
    from flynerf.sim.world import SPLITS

    with pytest.raises(ValueError, match="only use test scenes"):
        plan_heldout_variants(["courtyard", "village"])
    vs = plan_heldout_variants(None, 4)
    assert {v.scene for v in vs} == set(SPLITS["test"]) and len(vs) == 4 * len(SPLITS["test"])
    assert sum(v.coverage == "survey" for v in vs) == 2 * len(SPLITS["test"])
    assert not {v.name for v in vs} & {v.name for v in plan_variants(SPLITS["train"], 40) + plan_coverage_variants(
        SPLITS["train"], 40)}


def test_survey_variants_fly_the_missions_altitude_or_higher():
    from flynerf.sim.world import get_scene

    base = plan_coverage_variants(["rubble", "village"], 4)
    high = plan_coverage_variants(["rubble", "village"], 4, alt_offsets_m=(3.0, 5.0))
    assert all(v.survey_alt_offset_m == 0 and v.name.endswith("-csurvey") for v in base)
    assert all(v.survey_alt_offset_m in (3.0, 5.0) and "-a" in v.name for v in high)
    assert not {v.name for v in base} & {v.name for v in high}
    for v in (base[0], high[0]):
        scene = get_scene(v.scene, v.scene_seed)
        train, held, box = _poses(v, scene, 4)
        top = scene.bounds_array()[1][2]
        assert {round(p.position_m[2], 6) for p in train} == {round(top + 2.0 + v.survey_alt_offset_m, 6)}
        assert len(held) == 4 and box is not None


def test_generate_labels_and_resumes(tmp_path):
    vs = [NerfVariant("rubble", 1, 6, 10, seed=0), NerfVariant("rubble", 1, 12, 60, seed=1)]
    lines = []
    generate(tmp_path, vs[:1], eval_views=3, size=(48, 36), progress=lines.append)
    first = (tmp_path / "rows" / f"{vs[0].name}.jsonl").read_text()
    generate(tmp_path, vs, eval_views=3, size=(48, 36), progress=lines.append)  # continues: only the 2nd runs
    assert (tmp_path / "rows" / f"{vs[0].name}.jsonl").read_text() == first
    assert len(lines) == 2
    rows = load_rows(tmp_path)
    assert len(rows) == 6
    for r in rows:
        assert (tmp_path / r["path"]).is_file()
        assert r["label"] == (0 if (r["ssim"] < 0.7 and r["psnr"] < 20) else 1)
        assert {"position_m", "yaw_deg", "pitch_deg"} <= set(r["pose"])
    assert (tmp_path / "manifest.csv").read_text().count("\n") == 7
    b = balanced(rows)
    assert sum(r["label"] for r in b) * 2 == len(b)


def test_cli_train_export_score(tmp_path):
    """dataset -> train (scene split) -> export -> score, through the commands."""
    import subprocess
    import sys

    data = tmp_path / "data"
    vs = [NerfVariant("rubble", 1, 6, 5, seed=0), NerfVariant("rubble", 1, 20, 80, seed=1),
          NerfVariant("village", 2, 6, 5, seed=2), NerfVariant("village", 2, 20, 80, seed=3)]
    generate(data, vs, eval_views=3, size=(48, 36), progress=lambda m: None)
    run = lambda *a: subprocess.run([sys.executable, "-m", "flynerf", "evaluator", *a], capture_output=True,
                                    text=True, timeout=300)
    r = run("train", str(data), "--out", str(tmp_path / "m"), "--epochs", "2", "--test-scenes", "village")
    # seeded: the 5-step NeRFs give low-quality renders, the 80-step ones high, on both scenes
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["test_scenes"] == ["village"] and rep["n"] == 6 and 0 <= rep["accuracy"] <= 1
    r = run("export", str(tmp_path / "m"), "--out", str(tmp_path / "ev.onnx"))
    assert r.returncode == 0, r.stderr
    imgs = sorted((data / "renders").glob("*.png"))[:3]
    r = run("score", *map(str, imgs), "--model", str(tmp_path / "ev.onnx"), "--json")
    assert r.returncode == 0, r.stderr
    scores = json.loads(r.stdout)
    assert len(scores) == 3 and all(0 <= s["probability"] <= 1 for s in scores)


@pytest.mark.timeout(300)
def test_cli_train_on_every_scene_judged_on_test_scene_data(tmp_path):
    """``train --test-data``: every scene of DATA trained on, the held-out set reported; a test
    scene is never trained on, and no scene may be on both sides."""
    import subprocess
    import sys

    data, held = tmp_path / "data", tmp_path / "held"
    generate(data, [NerfVariant("rubble", 1, 6, 5, seed=0), NerfVariant("rubble", 1, 20, 80, seed=1)],
             eval_views=3, size=(48, 36), progress=lambda m: None)
    generate(held, [NerfVariant("courtyard", 3, 6, 5, seed=4), NerfVariant("courtyard", 3, 20, 80, seed=5)],
             eval_views=3, size=(48, 36), progress=lambda m: None)
    run = lambda *a: subprocess.run([sys.executable, "-m", "flynerf", "evaluator", *a], capture_output=True,
                                    text=True, timeout=240)
    r = run("train", str(data), "--out", str(tmp_path / "m2"), "--epochs", "1", "--test-data", str(held))
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["test_scenes"] == ["courtyard"] and rep["n"] == 6 and rep["test_data"] == str(held)
    # a test scene is never trained on, and the same scene cannot be on both sides
    r = run("train", str(held), "--out", str(tmp_path / "m3"), "--epochs", "1")
    assert r.returncode != 0 and "courtyard" in r.stderr and "train scenes" in r.stderr
    r = run("train", str(data), "--out", str(tmp_path / "m3"), "--epochs", "1", "--test-data", str(data))
    assert r.returncode != 0 and "both DATA and --test-data" in r.stderr


def test_restyled_variants_are_training_scenes_in_new_looks():
    from flynerf.sim.world import SPLITS

    with pytest.raises(ValueError, match="only use train scenes"):
        plan_restyled_variants(["courtyard"], 2)
    vs = plan_restyled_variants(SPLITS["train"], 10)
    assert vs == plan_restyled_variants(SPLITS["train"], 10)
    assert {v.scene for v in vs} == set(SPLITS["train"]) and len({v.restyle for v in vs}) == 10 and min(
        v.restyle for v in vs) > 0
    assert sum(v.coverage == "survey" for v in vs) == 5
    others = plan_variants(SPLITS["train"], 40) + plan_coverage_variants(SPLITS["train"], 40)
    assert not {v.name for v in vs} & {v.name for v in others} and all(v.restyle == 0 for v in others)


def test_generate_a_restyled_variant(tmp_path):
    v = NerfVariant("rubble", 1, 6, 10, seed=0, restyle=5)
    generate(tmp_path, [v], eval_views=2, size=(48, 36), progress=lambda m: None)
    rows = load_rows(tmp_path)
    assert len(rows) == 2 and rows[0]["settings"]["restyle"] == 5 and rows[0]["nerf"].endswith("-x5")
    # its ground-truth renders are of the restyled scene, not of the scene's own look
    from PIL import Image

    from flynerf.shared import geometry
    from flynerf.shared.messages import CapturePose, Intrinsics
    from flynerf.sim.world import get_scene, render, restyle

    assert add_truth_rows(tmp_path, size=(48, 36), progress=lambda m: None) == 2
    truth = [r for r in load_rows(tmp_path) if r.get("truth")][0]
    pose = CapturePose.from_dict(truth["pose"], 0)
    c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
    got = np.asarray(Image.open(tmp_path / truth["path"]), np.float32) / 255
    intr = Intrinsics(48, 36, *([0.5 * 48 / np.tan(np.radians(69.4) / 2)] * 2), 24, 18)
    want, plain = (render(s, c2w, intr).rgb for s in (restyle(get_scene("rubble", 1), 5), get_scene("rubble", 1)))
    assert np.abs(got - want).max() < 1 / 255 + 1e-6 and np.abs(got - plain).mean() > 0.02


@pytest.mark.parametrize("field, value, suffix", [("open_sky_margin_deg", 3.0, "-o3"), ("inner_share", 0.85, "-i0.85")])
def test_a_variant_trained_as_the_mission_trains_says_so_and_renders_otherwise(tmp_path, field, value, suffix):
    """--open-sky (the mission's open sky) and --inner-share (the mission's box of interest)
    train the variant's NeRF as the mission does: the name and the row say so, and the renders
    are not those of the same variant without it."""
    from PIL import Image

    v = NerfVariant("village", 2, 6, 12, seed=1, coverage="survey")
    other = dataclasses.replace(v, **{field: value})
    assert other.name == v.name + suffix
    for variant, out in ((v, tmp_path / "plain"), (other, tmp_path / "other")):
        generate(out, [variant], eval_views=2, size=(48, 36), progress=lambda m: None)
    plain, rows = load_rows(tmp_path / "plain"), load_rows(tmp_path / "other")
    assert rows[0]["settings"][field] == value and plain[0]["settings"][field] is None
    a, b = (np.asarray(Image.open(d / r[0]["path"]), np.float32) for d, r in ((tmp_path / "plain", plain), (tmp_path / "other", rows)))
    assert np.abs(a - b).mean() > 1e-3


def test_generate_a_far_ground_variant(tmp_path):
    """--far-ground trains the variant's NeRF with the mission's far ground: the name and the
    row say so, the checkpoint-free run still renders, and a far ground without the open sky
    (or at 0 m) is refused before anything is trained."""
    v = NerfVariant("village", 2, 6, 12, seed=1, coverage="survey", open_sky_margin_deg=3.0, far_ground_m=40.0)
    assert v.name.endswith("-o3-f40")
    generate(tmp_path, [v], eval_views=2, size=(48, 36), progress=lambda m: None)
    rows = load_rows(tmp_path)
    assert len(rows) == 2 and rows[0]["settings"]["far_ground_m"] == 40.0
    assert rows[0]["recipe"]["model.sampler.far_ground_m"] == 40.0 and rows[0]["recipe"]["model.sampler.open_sky"] is True
    with pytest.raises(ValueError, match="needs the open sky"):
        NerfVariant("village", 2, 6, 12, far_ground_m=40.0)
    with pytest.raises(ValueError, match="must be > 0"):
        NerfVariant("village", 2, 6, 12, open_sky_margin_deg=3.0, far_ground_m=0.0)


def test_a_variant_refuses_a_box_share_outside_0_1():
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="inner_share must lie strictly between 0 and 1"):
            NerfVariant("village", 2, 6, 12, inner_share=bad)


def test_cli_dataset_refuses_a_bad_open_sky_margin(tmp_path):
    from flynerf.ground.evaluator.cli import cmd_dataset

    flags = "--open-sky / --far-ground / --inner-share / --sky-profile: "
    with pytest.raises(SystemExit, match=flags + r"model.sampler.horizon_margin_deg must lie in \[0, 90\)"):
        cmd_dataset(["--out", str(tmp_path / "d"), "--open-sky", "120"])
    with pytest.raises(SystemExit, match=flags + "far_ground_m needs the open sky"):
        cmd_dataset(["--out", str(tmp_path / "d"), "--far-ground", "40"])
    with pytest.raises(SystemExit, match=flags + "model.sampler.far_ground_m must be > 0"):
        cmd_dataset(["--out", str(tmp_path / "d"), "--open-sky", "--far-ground", "-1"])
    with pytest.raises(SystemExit, match=flags + "inner_share must lie strictly between 0 and 1"):
        cmd_dataset(["--out", str(tmp_path / "d"), "--inner-share", "1"])
    with pytest.raises(SystemExit, match=flags + "sky_profile needs the open sky"):
        cmd_dataset(["--out", str(tmp_path / "d"), "--sky-profile", "8"])
    with pytest.raises(SystemExit, match=flags + "model.sky_profile must be 0 .none. or a whole number of cells >= 2"):
        cmd_dataset(["--out", str(tmp_path / "d"), "--open-sky", "--sky-profile", "1"])
    assert not (tmp_path / "d").exists()


def _toy_dataset(root, scenes=("arch_plaza", "containers"), evidence=False):
    """24 one-render NeRFs (open sky, far ground 40 m) over two training scenes, flat renders
    high and noisy ones low; the rows, written to ``root``. With ``evidence``, each render's
    evidence maps too: a high error where the render is low."""
    from PIL import Image

    rng = np.random.default_rng(0)
    (root / "renders").mkdir(parents=True)
    (root / "evidence").mkdir()
    rows = []
    for scene in scenes:
        for k in range(12):
            label = k % 2
            img = np.full((36, 48, 3), 0.5) + (0.0 if label else rng.normal(0, 0.3, (36, 48, 3)))
            path = f"renders/{scene}-{k}.png"
            Image.fromarray((np.clip(img, 0, 1) * 255).astype(np.uint8)).save(root / path)
            v = NerfVariant(scene, 0, 6, 10, seed=k, open_sky_margin_deg=3.0, far_ground_m=40.0)
            rows.append({"path": path, "scene": scene, "nerf": v.name, "settings": dataclasses.asdict(v),
                         "psnr": 25.0 if label else 12.0, "ssim": 0.9 if label else 0.3, "label": label})
            if evidence:
                ev = np.zeros((36, 48, 4), np.uint8)
                ev[..., 0], ev[..., 2], ev[..., 3] = (20 if label else 120), 3, 255
                rows[-1]["evidence"] = f"evidence/{scene}-{k}.png"
                Image.fromarray(ev).save(root / rows[-1]["evidence"])
    (root / "rows").mkdir()
    (root / "rows" / "all.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return rows


def test_train_on_held_out_nerfs_of_seen_scenes_is_a_diagnostic_that_is_not_shipped(tmp_path, capsys):
    """``--test-nerfs F`` holds out a fraction of DATA's NeRFs (seen scenes); its report says
    so, ``ship`` refuses it, and bad fractions or mixed splits are refused."""
    from flynerf.ground.evaluator.cli import cmd_ship, cmd_train

    rows = _toy_dataset(tmp_path / "d")
    assert cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m"), "--epochs", "1", "--test-nerfs", "0.25"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["split"] == "nerf" and rep["test_scenes"] == [] and len(rep["test_nerfs"]) == 6 and rep["n"] == 6
    assert set(rep["test_nerfs"]) <= {r["nerf"] for r in rows} and 0 <= rep["accuracy"] <= 1
    assert rep["n_train"] <= 18  # balanced from the 18 NeRFs left
    with pytest.raises(SystemExit, match="held-out NeRFs of its training scenes"):
        cmd_ship([str(tmp_path / "m"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")])
    assert not (tmp_path / "ship").exists()
    for bad in ("0", "1", "0.01", "-0.5"):
        with pytest.raises(SystemExit, match="--test-nerfs takes a fraction in"):
            cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m2"), "--test-nerfs", bad])
    with pytest.raises(SystemExit, match="not with --test-scenes or --test-data"):
        cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m2"), "--test-nerfs", "0.2", "--test-scenes", "containers"])
    # a scene split says so too
    assert cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m3"), "--epochs", "1"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["split"] == "scene"
    # soft targets: recorded, and sigmas that are not positive refused
    assert cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m6"), "--epochs", "1",
                      "--soft-labels", "1.5", "0.04"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["soft_labels"] == [1.5, 0.04]
    with pytest.raises(SystemExit, match="--soft-labels takes two positive sigmas .dB, SSIM., got 0 0.04"):
        cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m7"), "--soft-labels", "0", "0.04"])
    # the paper's protocol: renders drawn at random, their NeRFs and scenes shared with training; not shipped
    assert cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m4"), "--epochs", "1", "--test-renders", "0.25"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["split"] == "render" and rep["n"] == 6 and rep["test_scenes"] == []
    with pytest.raises(SystemExit, match="held-out renders of its training scenes"):
        cmd_ship([str(tmp_path / "m4"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")])
    # the evidence model needs the maps the dataset writes beside each render
    with pytest.raises(SystemExit, match="have no evidence maps"):
        cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m5"), "--epochs", "1", "--kind", "evidence"])


def test_the_evidence_model_is_fitted_on_every_scene_and_calibrated_out_of_fold(tmp_path, capsys):
    """``--calibrate-folds K``: the network is fitted on every training scene, its calibration
    on the scores of K networks each fitted without some of the scenes, on those scenes."""
    from flynerf.ground.evaluator.cli import cmd_ship, cmd_train

    _toy_dataset(tmp_path / "d", ("arch_plaza", "containers", "pillars"), evidence=True)
    base = [str(tmp_path / "d"), "--kind", "evidence", "--epochs", "2", "--test-scenes", "pillars"]
    assert cmd_train([*base, "--out", str(tmp_path / "m"), "--calibrate-folds", "2", "--calibration", "mixture"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["n_train"] == 24 and rep["calibration"]["folds"] == [["arch_plaza"], ["containers"]]
    cal = rep["calibration"]
    assert cal["n"] == 24 and cal["how"] == "mixture" and len(cal["scale_bias"]) == 4 and cal["scale_bias"][0] != 0
    assert set(cal["cross_fold_ece"]) == {"pooled", "mixture"} and 0 <= cal["cross_fold_ece"]["mixture"] <= 1
    assert json.loads((tmp_path / "m" / "config.json").read_text())["model"]["curves"] == 2
    assert cmd_ship([str(tmp_path / "m"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")]) == 0
    card = (tmp_path / "ship" / "MODEL_CARD.md").read_text()
    assert "out of fold" in card and "| arch_plaza | 12 | 6 | training, calibration out of fold |" in card
    assert "one curve a fold, their probabilities averaged" in card
    # the default: one curve over every fold's scores, as before mixtures
    assert cmd_train([*base, "--out", str(tmp_path / "p"), "--calibrate-folds", "2"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["calibration"]["how"] == "pooled" and len(rep["calibration"]["scale_bias"]) == 2
    assert json.loads((tmp_path / "p" / "config.json").read_text())["model"]["curves"] == 1
    with pytest.raises(SystemExit, match="give --calibrate-folds"):
        cmd_train([*base, "--out", str(tmp_path / "m3"), "--calibration", "mixture"])
    # a fold of one class has no curve of its own: refused, with what to do instead
    rows = [json.loads(line) for line in (tmp_path / "d" / "rows" / "all.jsonl").read_text().splitlines()]
    (tmp_path / "h" / "rows").mkdir(parents=True)
    for sub in ("renders", "evidence"):
        (tmp_path / "h" / sub).symlink_to(tmp_path / "d" / sub)
    (tmp_path / "h" / "rows" / "all.jsonl").write_text("".join(
        json.dumps({**r, "label": 1 if r["scene"] == "containers" else r["label"]}) + "\n" for r in rows))
    one_class = [str(tmp_path / "h"), *base[1:], "--calibrate-folds", "2"]
    with pytest.raises(SystemExit, match="group 1 holds only high renders.*give --calibration pooled or fewer folds"):
        cmd_train([*one_class, "--out", str(tmp_path / "h1"), "--calibration", "mixture"])
    assert cmd_train([*one_class, "--out", str(tmp_path / "h2")]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["calibration"]["cross_fold_ece"]["mixture"] is None
    # the default: two scenes kept out of fitting for the calibration (here one, as only two are left)
    assert cmd_train([*base, "--out", str(tmp_path / "m2"), "--calibrate-scenes", "containers"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["n_train"] == 12 and rep["calibration"]["scenes"] == ["containers"] and "folds" not in rep["calibration"]
    for extra, why in ((["--calibrate-folds", "3"], "takes 2 to 2"), (["--calibrate-folds", "1"], "takes 2 to 2"),
                       (["--calibrate-folds", "2", "--calibrate-scenes", "containers"], "not with --calibrate-scenes")):
        with pytest.raises(SystemExit, match=why):
            cmd_train([*base, "--out", str(tmp_path / "m3"), *extra])
    with pytest.raises(SystemExit, match="--calibrate-folds is for --kind evidence"):
        cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m3"), "--calibrate-folds", "2"])
    # an ensemble: each fold fits as many, the report gives each member's own figures, the card says so
    assert cmd_train([*base, "--out", str(tmp_path / "e"), "--calibrate-folds", "2", "--ensemble", "2"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["ensemble"] == 2 and len(rep["members"]) == 2 and rep["calibration"]["n"] == 24
    assert all(set(m) == {"accuracy", "roc_auc", "spearman_psnr", "ece"} for m in rep["members"])
    assert rep["params"] == 2 * json.loads((tmp_path / "m" / "config.json").read_text())["report"]["params"]
    assert cmd_ship([str(tmp_path / "e"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship2")]) == 0
    card = (tmp_path / "ship2" / "MODEL_CARD.md").read_text()
    assert "an ensemble of 2 such networks" in card and "2 more ensembles" in card
    assert json.loads((tmp_path / "ship2" / "model.json").read_text())["model"]["members"] == 2
    for extra, why in ((["--ensemble", "0"], "at least 1 network"),):
        with pytest.raises(SystemExit, match=why):
            cmd_train([*base, "--out", str(tmp_path / "e2"), *extra])
    with pytest.raises(SystemExit, match="more than 1 only with --kind evidence, got 2 with --kind paper"):
        cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "e3"), "--ensemble", "2"])


def test_ship_records_the_sky_its_nerfs_were_trained_with(tmp_path):
    """A model trained on open-sky renders says so in its card (the mission and the benchmark
    must render what it learned from); a mixed dataset records none."""
    from flynerf.ground.evaluator.cli import cmd_ship, cmd_train

    rows = _toy_dataset(tmp_path / "d")
    assert cmd_train([str(tmp_path / "d"), "--out", str(tmp_path / "m"), "--epochs", "1",
                      "--test-scenes", "containers"]) == 0
    assert cmd_ship([str(tmp_path / "m"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")]) == 0
    card = json.loads((tmp_path / "ship" / "model.json").read_text())
    assert card["open_sky_margin_deg"] == 3.0 and card["far_ground_m"] == 40.0 and card["test_scenes"] == ["containers"]
    assert "trained with the open sky" in (tmp_path / "ship" / "MODEL_CARD.md").read_text()
    assert "the ground beyond 40 m" in (tmp_path / "ship" / "MODEL_CARD.md").read_text()
    from flynerf.ground.evaluator import Scorer

    scorer = Scorer(tmp_path / "ship" / "evaluator.onnx")
    # the card holds the recipe as the config (dotted paths of a TrainConfig): what the mission diffs with its own
    assert scorer.recipe == card["nerf"] and scorer.recipe["model.sampler.open_sky"] is True
    assert scorer.recipe["model.sampler.horizon_margin_deg"] == 3.0 and scorer.recipe["model.sampler.far_ground_m"] == 40.0
    assert card["inner_share"] == 0.5 and scorer.recipe["inner_share"] == 0.5  # rows without a share: the engine's default
    assert card["sky_profile"] == 0 and scorer.recipe["model.sky_profile"] == 0  # rows without a profile: none
    text = (tmp_path / "ship" / "MODEL_CARD.md").read_text()
    assert "No NeRF's sky had a profile by elevation." in text and "took 0.5 of its grid's vertices" in text
    assert "- `model.sampler.far_ground_m`: 40.0" in text and "- `inner_share`" not in text  # the recipe, as it differs
    for r in rows:
        r["settings"]["inner_share"] = 0.85
    (tmp_path / "d" / "rows" / "all.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert cmd_ship([str(tmp_path / "m"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")]) == 0
    assert Scorer(tmp_path / "ship" / "evaluator.onnx").recipe["inner_share"] == 0.85
    for r in rows:
        r["settings"]["sky_profile"] = 8
    (tmp_path / "d" / "rows" / "all.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert cmd_ship([str(tmp_path / "m"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")]) == 0
    assert Scorer(tmp_path / "ship" / "evaluator.onnx").recipe["model.sky_profile"] == 8
    assert "a profile of 8 cells by elevation" in (tmp_path / "ship" / "MODEL_CARD.md").read_text()
    rows[2]["settings"]["sky_profile"] = 0  # and one NeRF without: no one profile
    rows[0]["settings"]["open_sky_margin_deg"] = None  # one fog render: the card cannot name one sky
    rows[0]["settings"].update(far_ground_m=None, sky_profile=0)  # and with it neither far ground nor profile
    rows[1]["settings"]["inner_share"] = None  # nor one share
    (tmp_path / "d" / "rows" / "all.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert cmd_ship([str(tmp_path / "m"), "--data", str(tmp_path / "d"), "--dest", str(tmp_path / "ship")]) == 0
    card = json.loads((tmp_path / "ship" / "model.json").read_text())
    assert card["open_sky_margin_deg"] is None and card["inner_share"] is None and card["sky_profile"] is None
    assert card["nerf"] is None and Scorer(tmp_path / "ship" / "evaluator.onnx").recipe is None  # no one recipe
    assert "The NeRFs' recipes differ" in (tmp_path / "ship" / "MODEL_CARD.md").read_text()


def test_a_variant_with_the_missions_sky_profile_says_so_and_renders_otherwise(tmp_path):
    """--sky-profile N (with --open-sky) trains the variant's NeRF with the mission's sky
    profile: the name and the row say so, and the renders are not those of the same variant
    without it; a profile without the open sky, or of one cell, is refused."""
    from PIL import Image

    v = NerfVariant("village", 2, 6, 12, seed=1, coverage="survey", open_sky_margin_deg=3.0)
    other = dataclasses.replace(v, sky_profile=8)
    assert other.name == v.name + "-k8"
    for variant, out in ((v, tmp_path / "plain"), (other, tmp_path / "other")):
        generate(out, [variant], eval_views=2, size=(48, 36), progress=lambda m: None)
    plain, rows = load_rows(tmp_path / "plain"), load_rows(tmp_path / "other")
    assert rows[0]["settings"]["sky_profile"] == 8 and plain[0]["settings"]["sky_profile"] == 0
    a, b = (np.asarray(Image.open(d / r[0]["path"]), np.float32) for d, r in ((tmp_path / "plain", plain), (tmp_path / "other", rows)))
    assert np.abs(a - b).mean() > 1e-3
    with pytest.raises(ValueError, match="sky_profile needs the open sky"):
        NerfVariant("village", 2, 6, 12, sky_profile=8)
    for bad in (1, -2, True, 2.5):
        with pytest.raises(ValueError, match="sky_profile must be 0"):
            NerfVariant("village", 2, 6, 12, open_sky_margin_deg=3.0, sky_profile=bad)
