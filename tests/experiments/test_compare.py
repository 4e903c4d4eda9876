"""Missions judged on one held-out set: the common poses (hand-made), and two mission folders
of real renders and a real tiny NeRF scored there by the command."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from flynerf.experiments.compare import common_poses, compare_missions
from flynerf.ground.mission.nerf import train_run
from flynerf.ground.nerf.config import TrainConfig
from flynerf.shared.messages import CapturePose
from flynerf.shared.survey import save_poses
from flynerf.sim.dataset import eval_sphere_poses, render_dataset, survey_poses
from flynerf.sim.world import get_scene


def _pose(x, y, z):
    return CapturePose((float(x), float(y), float(z)), 0.0, -30.0)


def test_common_poses_are_the_union_kept_away_from_every_trained_pose():
    a, b = [_pose(0, 0, 5), _pose(10, 0, 5)], [_pose(0, 10, 5), _pose(1.5, 0, 5)]
    trained = np.array([[10, 1, 5], [0, 10, 7.5]])
    kept = common_poses([a, b], trained, 2.0)
    assert [p.position_m for p in kept] == [(0.0, 0.0, 5.0), (0.0, 10.0, 5.0), (1.5, 0.0, 5.0)]
    assert [p.position_m for p in common_poses([a, b], trained, 2.6)] == [(0.0, 0.0, 5.0), (1.5, 0.0, 5.0)]
    assert len(common_poses([a, b], np.zeros((0, 3)), 2.0)) == 4
    with pytest.raises(ValueError, match="min_distance_m"):
        common_poses([a], trained, -1.0)


@pytest.fixture(scope="module")
def missions(tmp_path_factory):
    """Two finished-mission folders of the courtyard: one survey, a tiny NeRF, different
    held-out poses; the second trained its II arm on one more view."""
    root = tmp_path_factory.mktemp("missions")
    scene = get_scene("courtyard")
    views = survey_poses(scene, 8)
    first = root / "a" / "mission"
    render_dataset(scene, views, first / "train" / "I", downscale=30)
    train_run(first / "runs" / "I", first / "train" / "I", TrainConfig(seed=0), steps=20, say=lambda m: None)
    held = eval_sphere_poses(scene, 6, 3)
    second = root / "b" / "mission"
    shutil.copytree(first, second)
    render_dataset(scene, views + [held[0]], second / "train" / "II", downscale=30)
    shutil.copytree(first / "runs" / "I", second / "runs" / "II")
    for m, poses in ((first, held[:3]), (second, held[3:])):
        (m / "eval").mkdir()
        save_poses(m / "eval" / "heldout_poses.json", poses)
        (m / "report.json").write_text(json.dumps({"scene": "courtyard"}))
    return first, second, held


def test_each_missions_runs_are_scored_on_the_same_poses(missions):
    first, second, held = missions
    res = compare_missions([first, second], 0.5)
    assert res["scene"] == "courtyard" and res["poses"] == 5  # held[0] is the view "b" trained II on
    assert sorted(res["runs"]) == ["a/I", "b/I", "b/II"]
    assert res["runs"]["a/I"] == res["runs"]["b/I"] == res["runs"]["b/II"]  # the same weights, the same poses
    r = res["runs"]["a/I"]
    assert 5 < r["psnr_q10"] <= r["psnr_q25"] <= 60 and r["psnr_q10"] <= r["psnr_mean"]


def test_the_command_prints_one_line_and_refuses_what_it_cannot_compare(missions, tmp_path):
    first, second, _ = missions
    run = [sys.executable, "-m", "flynerf", "experiment", "compare"]
    out = subprocess.run(run + [str(first), str(second), "--min-distance", "0.5", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["poses"] == 5
    other = tmp_path / "c" / "mission"
    shutil.copytree(second, other)
    (other / "report.json").write_text(json.dumps({"scene": "monument"}))
    bad = subprocess.run(run + [str(first), str(other)], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "one simulated scene" in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run(run + [str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "no report.json" in bad.stderr and "Traceback" not in bad.stderr
