"""The dataset loader on small hand-written datasets of each format."""

import json
import math

import numpy as np
import pytest
from PIL import Image

from flynerf.ground.nerf.data import DatasetError, load_dataset

POSE = [[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 3], [0, 0, 0, 1]]  # OpenGL: looks down -z


def _png(path, w=8, h=6, rgba=None):
    path.parent.mkdir(parents=True, exist_ok=True)
    if rgba is None:
        Image.fromarray(np.full((h, w, 3), 100, np.uint8)).save(path)
    else:
        Image.fromarray(np.broadcast_to(np.asarray(rgba, np.uint8), (h, w, 4)).copy(), "RGBA").save(path)


def test_nerfstudio_per_frame_intrinsics_distortion_and_downscale(tmp_path):
    frames = []
    for i in range(4):
        _png(tmp_path / "images" / f"f{i}.png", 8, 6)
        frames.append({"file_path": f"images/f{i}.png", "transform_matrix": POSE, "fl_x": 10.0 + i, "fl_y": 11.0,
                       "cx": 4.0, "cy": 3.0, "w": 8, "h": 6})
    frames[1]["k1"] = 0.1
    body = {"camera_model": "OPENCV", "frames": frames, "applied_transform": np.eye(4)[:3].tolist()}
    (tmp_path / "transforms.json").write_text(json.dumps(body))
    ds = load_dataset(tmp_path, holdout_every=2)
    assert ds.fmt == "nerfstudio" and ds.background is None
    assert [k.fx for k in ds.intrinsics] == [10.0, 11.0, 12.0, 13.0]
    assert ds.intrinsics[0].distortion is None and ds.intrinsics[1].distortion == (0.1, 0.0, 0.0, 0.0)
    assert list(ds.test_idx) == [0, 2] and list(ds.train_idx) == [1, 3]
    assert ds.meta["applied_transform"] is not None
    # OpenGL -> OpenCV: the camera's +z (forward) is the file's -z; the position is kept
    assert np.allclose(ds.cam2world[0][:3, 2], [0, 0, -1]) and np.allclose(ds.cam2world[0][:3, 3], [0.5, 0, 3])
    half = load_dataset(tmp_path, downscale=2)
    k = half.intrinsics[0]
    assert half.hw == (3, 4) and (k.width, k.height, k.fx, k.cx) == (4, 3, 5.0, 2.0)


def test_training_rays_drawn_are_each_pixels_own_ray_and_colour(tmp_path):
    """The rays a training step draws, made from the pose and one direction table per camera,
    are the ones :func:`image_rays` gives each pixel (distortion and per-frame intrinsics too),
    with that pixel's colour; and they hold nothing per pixel beyond the images."""
    import torch

    from flynerf.ground.nerf.rays import image_rays
    from flynerf.ground.nerf.trainrays import TrainingRays

    rng = np.random.default_rng(0)
    frames = []
    for i in range(4):
        (tmp_path / "images").mkdir(exist_ok=True)
        Image.fromarray(rng.integers(0, 255, (6, 8, 3), dtype=np.uint8)).save(tmp_path / "images" / f"f{i}.png")
        pose = np.array(POSE, float)
        q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        pose[:3, :3] = q * np.array([1, 1, np.sign(np.linalg.det(q))])  # a rotation
        pose[:3, 3] += rng.normal(size=3)
        frames.append({"file_path": f"images/f{i}.png", "transform_matrix": pose.tolist(), "fl_x": 10.0 + i % 2,
                       "fl_y": 11.0, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6, "k1": 0.1 * (i % 2), "p1": 0.01 * i})
    (tmp_path / "transforms.json").write_text(json.dumps({"camera_model": "OPENCV", "frames": frames}))
    ds = load_dataset(tmp_path, holdout_every=0)
    rays = TrainingRays(ds, torch.device("cpu"))
    assert len(rays) == 4 * 48 and rays.kept is None and rays.images.data_ptr() == ds.images.ctypes.data  # a view
    o, d, rgb, img = rays.gather(torch.arange(len(rays)))
    want = [image_rays(ds.cam2world[i], ds.intrinsics[i]) for i in ds.train_idx]
    assert torch.allclose(o, torch.from_numpy(np.concatenate([w[0] for w in want])), atol=1e-6)
    assert torch.allclose(d, torch.from_numpy(np.concatenate([w[1] for w in want])), atol=1e-6)
    assert torch.equal(rgb, torch.from_numpy(ds.images[ds.train_idx].reshape(-1, 3)))
    assert torch.equal(img, torch.arange(4).repeat_interleave(48))


def test_instant_ngp_focal_from_angles_and_unbounded_hint(tmp_path):
    _png(tmp_path / "a.png", 8, 6)
    body = {"camera_angle_x": 2 * math.atan(0.5), "aabb_scale": 16,
            "frames": [{"file_path": "a", "transform_matrix": POSE}]}  # no suffix: found as a.png
    (tmp_path / "transforms.json").write_text(json.dumps(body))
    ds = load_dataset(tmp_path, holdout_every=0)
    assert ds.fmt == "instant-ngp" and ds.unbounded_hint
    k = ds.intrinsics[0]
    assert (k.width, k.height) == (8, 6) and k.fx == pytest.approx(8.0) and k.fy == pytest.approx(8.0)


def test_blender_rgba_is_composited_on_white_and_the_alpha_dropped(tmp_path):
    for split in ("train", "test"):
        _png(tmp_path / split / "r_0.png", 4, 4, rgba=(200, 0, 0, 128))
        (tmp_path / f"transforms_{split}.json").write_text(json.dumps(
            {"camera_angle_x": 0.7, "frames": [{"file_path": f"./{split}/r_0", "transform_matrix": POSE}]}))
    ds = load_dataset(tmp_path)
    assert ds.fmt == "blender" and np.allclose(ds.background, 1.0)
    assert ds.images.shape == (2, 4, 4, 3)
    a = 128 / 255
    assert np.allclose(ds.images[0, 0, 0], [200 / 255 * a + (1 - a), 1 - a, 1 - a], atol=1e-6)
    assert list(ds.train_idx) == [0] and list(ds.test_idx) == [1]
    black = load_dataset(tmp_path, background=(0, 0, 0))
    assert np.allclose(black.images[0, 0, 0], [200 / 255 * a, 0, 0], atol=1e-6)


@pytest.mark.parametrize("extra, message", [
    ({"camera_model": "OPENCV_FISHEYE"}, "camera_model 'OPENCV_FISHEYE' is not supported"),
    ({"is_fisheye": True}, "fisheye cameras"),
    ({"k3": 0.01}, "distortion terms k3 are not supported"),
    ({"fl_x": None, "camera_angle_x": None}, "no focal length"),
])
def test_cameras_it_cannot_model_are_refused_with_the_frame_named(tmp_path, extra, message):
    _png(tmp_path / "a.png")
    frame = {"file_path": "a.png", "transform_matrix": POSE, "fl_x": 10.0, **extra}
    frame = {k: v for k, v in frame.items() if v is not None}
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": [frame]}))
    with pytest.raises(DatasetError, match=message) as e:
        load_dataset(tmp_path)
    assert "frames[0]" in str(e.value)


def test_bad_poses_and_mixed_sizes_are_refused(tmp_path):
    _png(tmp_path / "a.png", 8, 6)
    _png(tmp_path / "b.png", 10, 6)
    good = {"file_path": "a.png", "transform_matrix": POSE, "fl_x": 10.0}
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": [good, {**good, "transform_matrix": [[1, 2]]}]}))
    with pytest.raises(DatasetError, match=r"frames\[1\]: transform_matrix must be a finite 4x4"):
        load_dataset(tmp_path)
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": [good, {**good, "file_path": "b.png"}]}))
    with pytest.raises(DatasetError, match="images of different sizes"):
        load_dataset(tmp_path)


def test_a_dataset_too_big_to_train_on_is_refused_before_loading_with_a_size_that_fits(tmp_path, monkeypatch):
    from flynerf.ground.nerf import data
    from flynerf.ground.nerf.data import BYTES_PER_PIXEL, check_memory

    check_memory("ds", 300, 960, 540, available=8 * 2**30)  # a drone mission's capture trains within 8 GiB
    check_memory("ds", 60, 1920, 1080, available=8 * 2**30)  # 3.7 GiB of 8: fine
    with pytest.raises(DatasetError, match=r"60 images of 1920x1080 need about 3.7 GiB.*--max-size (\d+)") as e:
        check_memory("ds", 60, 1920, 1080, available=2 * 2**30)
    fit = int(str(e.value).split("--max-size ")[1].split(",")[0])
    check_memory("ds", 60, fit, round(fit * 1080 / 1920), available=2 * 2**30)  # the advice works

    frames = []
    for i in range(3):
        _png(tmp_path / f"f{i}.png", 40, 30)
        frames.append({"file_path": f"f{i}.png", "transform_matrix": POSE, "fl_x": 30.0})
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": frames}))
    loaded = []
    real_load = data._load_image
    monkeypatch.setattr(data, "_load_image", lambda *a: loaded.append(a) or real_load(*a))
    monkeypatch.setattr(data, "available_memory", lambda: 3 * 40 * 30 * BYTES_PER_PIXEL)  # just too little
    with pytest.raises(DatasetError, match=r"3 images of 40x30 .* \(--max-size 28, or --downscale\)"):
        load_dataset(tmp_path)
    assert not loaded  # refused before any image was read
    assert load_dataset(tmp_path, max_size=28).hw == (21, 28)


def test_train_command_says_what_is_wrong_with_a_dataset_without_a_traceback(tmp_path):
    import subprocess
    import sys

    (tmp_path / "transforms.json").write_text(json.dumps({"frames": []}))
    out = subprocess.run([sys.executable, "-m", "flynerf", "train", str(tmp_path), "--out", str(tmp_path / "run"),
                          "--steps", "1"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "'frames' must be a non-empty list" in out.stderr and not (tmp_path / "run").exists()


def _two_colour_dataset(tmp_path, mask_frame0=True):
    img = np.zeros((6, 8, 3), np.uint8)
    img[:, :4] = (255, 0, 0)
    img[:, 4:] = (0, 255, 0)
    frames = []
    for i in range(2):
        (tmp_path / "images").mkdir(exist_ok=True)
        Image.fromarray(img).save(tmp_path / "images" / f"f{i}.png")
        frames.append({"file_path": f"images/f{i}.png", "transform_matrix": POSE, "fl_x": 8.0, "cx": 4.0, "cy": 3.0})
    if mask_frame0:
        m = np.full((6, 8), 255, np.uint8)
        m[:, :4] = 0  # the red half of frame 0 is not to be trained on
        (tmp_path / "masks").mkdir(exist_ok=True)
        Image.fromarray(m).save(tmp_path / "masks" / "f0.png")
        frames[0]["mask_path"] = "masks/f0.png"
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": frames}))


def test_masked_pixels_are_not_trained_on(tmp_path):
    import torch

    from flynerf.ground.nerf.model import ModelConfig
    from flynerf.ground.nerf.config import TrainConfig
    from flynerf.ground.nerf.trainer import Trainer

    _two_colour_dataset(tmp_path)
    ds = load_dataset(tmp_path, holdout_every=0)
    assert ds.masks.shape == (2, 6, 8) and ds.masks[1].all() and ds.masks[0].sum() == 24
    assert load_dataset(tmp_path, holdout_every=0, downscale=2).masks.shape == (2, 3, 4)
    tr = Trainer(ds, TrainConfig(model=ModelConfig(antialias=True)), log=lambda m: None)
    rays = tr.rays
    _, d, rgb, img = rays.gather(torch.arange(len(rays)))
    img0 = img == 0
    assert len(rays) == 24 + 48 and int(img0.sum()) == 24
    assert torch.all(rgb[img0] == torch.tensor([0.0, 1.0, 0.0]))  # no red ray from frame 0
    # every anti-aliased ray's sub-pixel rays lie around that ray's own direction
    edge = rays.sub_slot >= 0
    assert int(edge[img0].sum()) > 0 and int(edge[~img0].sum()) > 0
    own = d[edge]
    subs = rays.sub_d[rays.sub_slot[edge]]
    assert torch.all((subs * own[:, None]).sum(-1) > 0.995)
    tr.train_step(0.0)  # and it trains

    (tmp_path / "masks" / "f0.png").unlink()
    with pytest.raises(DatasetError, match=r"frames\[0\]: mask .* does not exist"):
        load_dataset(tmp_path)
    Image.fromarray(np.zeros((3, 4), np.uint8)).save(tmp_path / "masks" / "f0.png")
    with pytest.raises(DatasetError, match=r"frames\[0\]: mask .* is 4x3, its image 8x6"):
        load_dataset(tmp_path)
    Image.fromarray(np.zeros((6, 8), np.uint8)).save(tmp_path / "masks" / "f0.png")
    body = json.loads((tmp_path / "transforms.json").read_text())
    body["frames"][1]["mask_path"] = "masks/f0.png"
    (tmp_path / "transforms.json").write_text(json.dumps(body))
    with pytest.raises(ValueError, match="every training pixel is masked out"):
        Trainer(load_dataset(tmp_path, holdout_every=0), TrainConfig(), log=lambda m: None)


@pytest.mark.parametrize("change, message", [
    ({"w": "abc"}, r"frames\[0\]: 'w' must be a whole number > 0, got 'abc'"),
    ({"fl_x": float("nan")}, r"frames\[0\]: 'fl_x' must be a number > 0, got nan"),
    ({"fl_x": -3.0}, r"frames\[0\]: 'fl_x' must be a number > 0"),
    ({"cx": "middle"}, r"frames\[0\]: 'cx' must be a finite number, got 'middle'"),
    ({"k1": float("inf")}, r"frames\[0\]: 'k1' must be a finite number, got inf"),
    ({"file_path": "/etc/hostname"}, r"frames\[0\]: file_path '/etc/hostname' leads outside the dataset folder"),
    ({"file_path": "../outside.png"}, r"frames\[0\]: file_path '../outside.png' leads outside the dataset folder"),
    ({"file_path": 7}, r"frames\[0\]: file_path must be a path, got 7"),
    ({"mask_path": "../outside.png"}, r"frames\[0\]: mask_path '../outside.png' leads outside the dataset folder"),
])
def test_a_users_transforms_with_bad_fields_is_refused_naming_the_file_and_the_field(tmp_path, change, message):
    """A transforms.json from elsewhere: a non-numeric or non-finite camera field, or a path out
    of the dataset folder, is one DatasetError naming the file, the frame and the field."""
    root = tmp_path / "ds"
    _png(root / "a.png")
    _png(tmp_path / "outside.png")
    frame = {"file_path": "a.png", "transform_matrix": POSE, "fl_x": 10.0, **change}
    (root / "transforms.json").write_text(json.dumps({"frames": [frame]}))
    with pytest.raises(DatasetError, match=message) as e:
        load_dataset(root)
    assert str(root / "transforms.json") in str(e.value)


def test_a_truncated_or_unreadable_image_is_refused_naming_it(tmp_path):
    from PIL import Image

    img = (np.random.default_rng(0).random((24, 32, 3)) * 255).astype(np.uint8)
    Image.fromarray(img).save(tmp_path / "a.jpg", quality=90)
    whole = (tmp_path / "a.jpg").read_bytes()
    (tmp_path / "b.jpg").write_bytes(whole[: len(whole) // 2])  # the header is whole, the body cut
    (tmp_path / "c.jpg").write_bytes(b"not an image at all")
    good = {"file_path": "a.jpg", "transform_matrix": POSE, "fl_x": 30.0}
    for name, what in (("b.jpg", r"frames\[1\]: cannot read image .*b.jpg: image file is truncated"),
                       ("c.jpg", r"frames\[1\]: cannot read image .*c.jpg")):
        (tmp_path / "transforms.json").write_text(json.dumps({"frames": [good, {**good, "file_path": name}]}))
        with pytest.raises(DatasetError, match=what):
            load_dataset(tmp_path)
