import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from flynerf.shared import geometry as g
from flynerf.shared.messages import Intrinsics
from flynerf.sim.world import SPLITS, Box, Material, Scene, Sphere, check_split, get_scene, render, scene_names

INTR = Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0)


def bare_scene(*prims) -> Scene:
    return Scene("t", 0, "train", "test scene", tuple(prims), Material("checker", 1.0),
                 ((-5, -5, 0), (5, 5, 3)), ((-10, -10, 1), (10, 10, 10)), (0, 0, 0), shadows=False)


def test_renders_are_deterministic():
    s = get_scene("courtyard")
    c2w = g.look_at_cam2world([12, -10, 7], s.look_at)
    a, b = render(s, c2w, INTR), render(s, c2w, INTR)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m)
    assert a.rgb.shape == (48, 64, 3) and a.rgb.dtype == np.float32


def test_ground_depth_matches_geometry():
    # camera 10 m above the ground looking straight down: z-depth is 10 m at every pixel
    c2w = g.look_at_cam2world([0, 0, 10], [0, 0, 0])
    out = render(bare_scene(), c2w, INTR)
    assert np.allclose(out.depth_m, 10.0, atol=1e-3)
    # tilted camera: depth along the optical axis of the ground point seen at each pixel
    c2w = g.look_at_cam2world([0, -10, 5], [0, 0, 0])
    out = render(bare_scene(), c2w, INTR)
    v = np.arange(48) + 0.5
    ray_cam = np.stack([np.zeros(48), (v - 24) / 50, np.ones(48)], -1)  # central column
    d_world = ray_cam @ c2w[:3, :3].T
    z = -5.0 / d_world[:, 2]  # hits ground at z = 0 after travelling z (camera z = 1 per unit)
    col = out.depth_m[:, 32]
    hit = (d_world[:, 2] < 0) & np.isfinite(col)  # beyond the ground's 60 m extent: sky
    assert hit.sum() >= 40
    # pixel column 32 is centred at x = 32.5, half a pixel off the axis: 1e-3 relative slack
    assert np.allclose(col[hit], z[hit], rtol=2e-3)


def test_sphere_depth_and_position():
    # a sphere 2 m east of the look-at point, camera south looking north: it must appear right of centre
    s = bare_scene(Sphere((2.0, 0.0, 1.0), 0.5, Material("solid")))
    c2w = g.look_at_cam2world([0, -10, 1], [0, 0, 1])
    out = render(s, c2w, INTR)
    ys, xs = np.nonzero(out.hit == 0)
    # projection of the sphere centre: x_cam = 2, z_cam = 10 -> u = 50 * 2 / 10 + 32 = 42
    assert abs(xs.mean() + 0.5 - 42.0) < 1.0
    assert abs(ys.mean() + 0.5 - 24.0) < 1.0  # same height as the camera: image centre row
    # depth at the sphere's centre pixel: the near surface, 10 - 0.5 m along z (approximately)
    zc = out.depth_m[24, 42]
    assert 9.4 < zc < 9.6


def test_up_is_up():
    # a tall box: its top must be near the top of the image (row 0), the ground at the bottom
    s = bare_scene(Box((0, 0, 2.0), (1.0, 1.0, 4.0), Material("solid")))
    out = render(s, g.look_at_cam2world([0, -8, 2], [0, 0, 2]), INTR)
    assert out.hit[47, 0] == -1  # ground at the bottom-left corner
    assert out.hit[0, 0] == -2  # sky at the top-left corner
    assert out.hit[14, 32] == 0 and out.hit[8, 32] == -2  # top edge at z = 4 m: row ~10.7


def test_scene_library_and_split():
    names = scene_names()
    assert len(names) >= 6 and len(set(names)) == len(names)
    assert set(SPLITS["train"]).isdisjoint(SPLITS["test"])
    for n in names:
        s = get_scene(n)
        assert s.split == ("test" if n in SPLITS["test"] else "train")
        assert len(s.obstacles()) >= 3
        lo, hi = s.bounds_array()
        assert np.all(hi > lo)
    assert get_scene("rubble", 1) != get_scene("rubble", 2)
    assert get_scene("rubble", 1) == get_scene("rubble", 1)
    with pytest.raises(ValueError, match="only use train scenes"):
        check_split(["arch_plaza", "courtyard"], "train", "the evaluator's data")


def test_scenes_hold_their_objects_and_vary_by_seed():
    # the scene types laid out by their seed: every object inside the region to reconstruct (the
    # mission's box), the survey 2 m above it inside the flight volume, and a new seed a new layout
    for n in ("walled_garden", "silos", "canopies", "stepped_plaza"):
        assert n in SPLITS["train"]
        layouts = set()
        for seed in range(5):
            s = get_scene(n, seed)
            lo, hi = s.bounds_array()
            fv = s.flight_volume_array()
            boxes = np.array([p.aabb for p in s.primitives])
            assert np.all(boxes[:, 0] >= lo - 1e-9) and np.all(boxes[:, 1] <= hi + 1e-9), (n, seed)
            assert np.all(lo[:2] >= fv[0][:2]) and np.all(hi[:2] <= fv[1][:2]) and hi[2] + 2.0 <= fv[1][2], (n, seed)
            assert np.all(np.asarray(s.look_at) >= lo) and np.all(np.asarray(s.look_at) <= hi)
            layouts.add(tuple(np.round(boxes.ravel(), 3)))
        assert len(layouts) == 5, n


def test_cli_scenes_json():
    out = subprocess.run([sys.executable, "-m", "flynerf", "sim", "scenes", "--json"], capture_output=True,
                         text=True, timeout=60)
    assert json.loads(out.stdout) == SPLITS


def test_dataset_command(tmp_path):
    out = subprocess.run([sys.executable, "-m", "flynerf", "sim", "dataset", "pillars", "--n", "4", "--out",
                          str(tmp_path), "--downscale", "20", "--depth"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    body = json.loads((tmp_path / "transforms.json").read_text())
    assert len(body["frames"]) == 4 and body["w"] == 96 and body["h"] == 54
    assert all((tmp_path / f["file_path"]).is_file() for f in body["frames"])
    # OpenGL convention: a survey camera looks (-z) toward the look-at point
    f = body["frames"][0]
    c2w = np.array(f["transform_matrix"])
    to_target = np.array(body["look_at"]) - c2w[:3, 3]
    assert np.dot(-c2w[:3, 2], to_target / np.linalg.norm(to_target)) > 0.999


def test_camera_realism():
    from flynerf.sim.camera import CameraRealism, SimCamera, d435i_intrinsics

    scene = get_scene("pillars")
    c2w = g.look_at_cam2world([12, -10, 6], scene.look_at)
    intr = d435i_intrinsics(30)  # 64x36
    assert (intr.width, intr.height) == (64, 36)
    clean, _, _ = SimCamera(scene, intr).capture(c2w)
    # no realism: the frame is the renderer's image at that pose
    assert np.abs(clean.astype(float) / 255 - render(scene, c2w, intr).rgb).max() <= 0.5 / 255 + 1e-6
    noisy_a, _, _ = SimCamera(scene, intr, realism=CameraRealism(noise_std=0.05, seed=1)).capture(c2w)
    noisy_b, _, _ = SimCamera(scene, intr, realism=CameraRealism(noise_std=0.05, seed=1)).capture(c2w)
    assert np.array_equal(noisy_a, noisy_b) and np.abs(noisy_a.astype(int) - clean).mean() > 2
    dark, _, _ = SimCamera(scene, intr, realism=CameraRealism(gain=0.3)).capture(c2w)
    assert dark.mean() < 0.4 * clean.mean()
    blurred, _, _ = SimCamera(scene, intr, realism=CameraRealism(exposure_s=0.1)).capture(c2w, velocity_mps=[8, 0, 0])
    gx = lambda im: np.abs(np.diff(im.astype(float), axis=1)).mean()
    assert gx(blurred) < gx(clean)  # horizontal motion smears horizontal detail


def test_blender_pixels_are_box_filtered_sub_pixel_samples(tmp_path):
    """A Blender-format pixel is the mean of its k x k sub-pixel renders: composited on the
    white background it equals the big render's block mean; silhouette pixels are partly
    covered."""
    from PIL import Image

    from flynerf.sim.blender import _box_down, render_blender_dataset

    rgb = np.zeros((4, 4, 3), np.float32)
    rgb[:2, :2] = (1.0, 0.0, 0.0)
    alpha = np.zeros((4, 4), np.float32)
    alpha[:2, :2] = 1.0
    alpha[0, 2] = 1.0  # one of four sub-pixels of the top-right pixel, black
    out = _box_down(rgb, alpha, 2)
    assert out.shape == (2, 2, 4)
    np.testing.assert_allclose(out[0, 0], (1, 0, 0, 1))
    np.testing.assert_allclose(out[0, 1], (0, 0, 0, 0.25))
    np.testing.assert_allclose(out[1, 1, 3], 0.0)

    ds = render_blender_dataset("totem", tmp_path, size=24, n_train=1, n_val=0, n_test=0, seed=1, supersample=3)
    body = json.loads((ds / "transforms_train.json").read_text())
    c2w = g.opencv_from_opengl_c2w(np.array(body["frames"][0]["transform_matrix"]))
    f = 0.5 * 72 / np.tan(0.5 * body["camera_angle_x"])
    big = render(get_scene("totem"), c2w, Intrinsics(72, 72, f, f, 36, 36))
    on_white = big.rgb * big.alpha[..., None] + (1 - big.alpha[..., None])
    want = on_white.reshape(24, 3, 24, 3, 3).mean((1, 3))
    a = np.asarray(Image.open(ds / "train" / "r_0.png"), np.float32) / 255
    got = a[..., :3] * a[..., 3:] + (1 - a[..., 3:])
    assert np.abs(got - want).max() < 3 / 255
    assert ((a[..., 3] > 0.05) & (a[..., 3] < 0.95)).sum() > 10  # silhouettes partly covered


def test_blender_dataset_command_refuses_a_bad_supersample(tmp_path):
    out = subprocess.run([sys.executable, "-m", "flynerf", "sim", "dataset", "totem", "--format", "blender", "--out",
                          str(tmp_path / "ds"), "--supersample", "0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--supersample: 0 is out of range (1-16)" in out.stderr
    assert not (tmp_path / "ds").exists()


def test_restyle_redresses_surfaces_and_keeps_geometry():
    from flynerf.sim.world import restyle

    scene = get_scene("arch_plaza", 3)
    a, b = restyle(scene, 1), restyle(scene, 2)
    assert a == restyle(scene, 1)  # seeded
    assert a.name == scene.name and a.split == scene.split and a.bounds == scene.bounds
    assert len(a.primitives) == len(scene.primitives)
    for p, q in zip(scene.primitives, a.primitives):
        assert type(p) is type(q) and p == dataclasses.replace(q, material=p.material)  # the same shape, re-dressed
        assert (q.material.texture == "solid") == (p.material.texture == "solid")  # thin parts stay plain
    assert a.ground != scene.ground or a.sun_dir != scene.sun_dir
    assert [p.material for p in a.primitives] != [p.material for p in b.primitives]
    cam = g.look_at_cam2world([9, -9, 6], scene.look_at)
    ra, r0 = render(a, cam, INTR), render(scene, cam, INTR)
    assert np.array_equal(ra.depth_m, r0.depth_m)  # the same geometry seen ...
    assert np.abs(ra.rgb - r0.rgb).mean() > 0.02  # ... in a different look
