import numpy as np
import pytest
from scipy import ndimage

from flynerf.ground.inputfilter import InputFilter, filter_frames, frame_stats


def textured(seed):
    rng = np.random.default_rng(seed)
    return (np.clip(0.5 + 0.25 * rng.standard_normal((60, 80, 3)), 0, 1) * 255).astype(np.uint8)


def test_blurred_and_badly_exposed_frames_are_rejected():
    good = [textured(i) for i in range(6)]
    blurred = ndimage.gaussian_filter(textured(9).astype(float), (3, 3, 0)).astype(np.uint8)
    dark = (textured(10) * 0.1).astype(np.uint8)
    bright = np.full((60, 80, 3), 250, np.uint8)
    keep, why = filter_frames(good + [blurred, dark, bright])
    assert keep[:6] == [True] * 6
    assert why[6:] == ["blurred", "underexposed", "overexposed"]


def test_soft_scene_is_judged_against_its_own_flight():
    soft = [ndimage.gaussian_filter(textured(i).astype(float), (2, 2, 0)).astype(np.uint8) for i in range(5)]
    assert all(filter_frames(soft)[0])
    assert frame_stats(soft[0])["sharpness"] < frame_stats(textured(0))["sharpness"]
    assert not any(filter_frames(soft, InputFilter(min_sharpness_ratio=2.0))[0])
    with pytest.raises(ValueError):
        frame_stats(np.zeros((4, 4)))


def test_a_dim_low_contrast_view_is_not_called_blurred():
    good = [textured(i) for i in range(6)]
    dim = (96 + (textured(20).astype(float) - 128) * 0.08).astype(np.uint8)  # a sharp wall in shade
    blurred = ndimage.gaussian_filter(textured(21).astype(float), (3, 3, 0)).astype(np.uint8)
    keep, why = filter_frames(good + [dim, blurred])
    assert keep[6] and why[7] == "blurred"


def soft(seed, sigma):
    return ndimage.gaussian_filter(textured(seed).astype(float), (sigma, sigma, 0)).astype(np.uint8)


def _mission_with(tmp_path, flights):
    import json

    from PIL import Image

    from flynerf.ground.mission.config import MissionConfig
    from flynerf.ground.mission.mission import Mission

    for name, imgs in flights.items():
        d = tmp_path / "data" / "drone1" / name
        (d / "images").mkdir(parents=True)
        frames = []
        for k, im in enumerate(imgs):
            Image.fromarray(im).save(d / "images" / f"{k:03d}.png")
            frames.append({"file_path": f"images/{k:03d}.png", "transform_matrix": np.eye(4).tolist()})
        (d / "transforms.json").write_text(json.dumps({"fl_x": 50.0, "fl_y": 50.0, "cx": 40.0, "cy": 30.0, "w": 80,
                                                       "h": 60, "frames": frames}))
    m = Mission(tmp_path, MissionConfig())
    body = json.loads((m.training_set("II", ["survey", "plan1"]) / "transforms.json").read_text())
    return m, [f["file_path"] for f in body["frames"]]


def test_the_mission_judges_a_plan_flight_against_the_whole_training_set(tmp_path):
    # a short plan flight that mixes close-ups of fine texture with plain views (as sharp as
    # the survey's): judged alone, its median is the close-ups' and the plain views would go
    flights = {"survey": [soft(i, 1.5) for i in range(8)],
               "plan1": [textured(10 + i) for i in range(4)] + [soft(20 + i, 1.5) for i in range(3)] + [soft(30, 3)]}
    assert filter_frames(flights["plan1"])[0] == [True] * 4 + [False] * 4  # the plan flight on its own
    m, kept = _mission_with(tmp_path, flights)
    assert len(kept) == 8 + 7 and not any(p.endswith("plan1/images/007.png") for p in kept)
    assert m.rejected_inputs == {"blurred": 1}  # the one truly blurred frame


def test_the_mission_judges_a_plan_flight_against_its_own_frames_too(tmp_path):
    # a plan that goes where the survey did not sees plainer things than the survey (tower_yard:
    # low views of plain walls and sky): judged with the survey alone, most of it would go
    flights = {"survey": [textured(i) for i in range(8)],
               "plan1": [soft(20 + i, 1.5) for i in range(7)] + [textured(40)]}
    everything = flights["survey"] + flights["plan1"]
    assert sum(filter_frames(everything)[0]) == 9  # one median over both flights: 7 plan views go
    groups = ["survey"] * 8 + ["plan1"] * 8
    assert all(filter_frames(everything, groups=groups)[0])
    m, kept = _mission_with(tmp_path, flights)
    assert len(kept) == 16 and m.rejected_inputs == {}
    # a frame blurred within its own flight and against the whole set still goes
    keep, why = filter_frames(everything + [soft(50, 3)], groups=groups + ["plan1"])
    assert keep == [True] * 16 + [False] and why[-1] == "blurred"
    with pytest.raises(ValueError, match="a label per frame: 2 labels for 16 frames"):
        filter_frames(everything, groups=["a", "b"])
