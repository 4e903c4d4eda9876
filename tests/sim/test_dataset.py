"""Simulated datasets whose poses carry an estimate's error (`flynerf sim dataset --pose-noise`)."""

import json

import numpy as np

from flynerf.sim.cli import main as sim_main


def _frames(root):
    return json.loads((root / "transforms.json").read_text())["frames"]


def _turn_deg(a, b):
    r = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def test_a_noisy_survey_writes_the_same_images_and_true_poses_on_every_nth_frame(tmp_path):
    common = ["dataset", "courtyard", "--poses", "survey", "--n", "18", "--downscale", "60"]
    assert sim_main(common + ["--out", str(tmp_path / "exact")]) == 0
    assert sim_main(common + ["--out", str(tmp_path / "noisy"), "--pose-noise", "0.2", "--pose-noise-deg", "1.5",
                              "--exact-every", "6"]) == 0
    exact, noisy = _frames(tmp_path / "exact"), _frames(tmp_path / "noisy")
    shifts, turns = [], []
    for i, (e, n) in enumerate(zip(exact, noisy)):
        assert (tmp_path / "exact" / e["file_path"]).read_bytes() == (tmp_path / "noisy" / n["file_path"]).read_bytes()
        te, tn = np.asarray(e["transform_matrix"]), np.asarray(n["transform_matrix"])
        if i % 6 == 0:
            assert np.allclose(te, tn)  # held out with --holdout-every 6: the true view
            continue
        shifts.append(np.linalg.norm(tn[:3, 3] - te[:3, 3]))
        turns.append(_turn_deg(te, tn))
        assert np.allclose(tn[:3, :3].T @ tn[:3, :3], np.eye(3), atol=1e-9)  # still a rotation
    # 15 frames of a 3-axis error: the RMS near the given sigma times sqrt(3)
    assert 0.2 < np.sqrt(np.mean(np.square(shifts))) < 0.5
    assert 1.5 < np.sqrt(np.mean(np.square(turns))) < 3.8


def test_pose_noise_on_a_blender_dataset_is_refused_in_one_line(tmp_path, capsys):
    rc = sim_main(["dataset", "totem", "--format", "blender", "--out", str(tmp_path / "b"), "--pose-noise", "0.1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "nerfstudio and instant-ngp" in err
    assert not (tmp_path / "b").exists()
