"""The handheld phone capture (instant-ngp format) and the simulator's distorted camera."""

import json

import numpy as np
import pytest

from flynerf.shared import geometry as g
from flynerf.shared.messages import Intrinsics
from flynerf.sim.phone import PHONE_DISTORTION, render_phone_dataset, walk_poses
from flynerf.sim.world import get_scene, render
from flynerf.sim.world.render import camera_rays, trace


def test_distort_and_undistort_are_inverses():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.7, 0.7, (2, 500))
    xd, yd = g.distort(x, y, PHONE_DISTORTION)
    assert np.abs(xd - x).max() > 1e-3  # it does move points
    xu, yu = g.undistort(xd, yd, PHONE_DISTORTION)
    assert np.allclose(xu, x, atol=1e-7) and np.allclose(yu, y, atol=1e-7)


def test_a_distorted_render_sees_what_its_rays_hit():
    """The per-primitive culling boxes, bent by the distortion, lose no hit: the render's
    surface ids equal tracing every pixel's (undistorted) ray against every primitive."""
    scene = get_scene("monument")
    k = Intrinsics(80, 60, 45.0, 45.0, 40.3, 29.8, (-0.25, 0.08, 0.004, -0.003))  # strong barrel
    c2w = g.look_at_cam2world([6.5, -3.0, 1.6], [0, 0, 2.5])
    out = render(scene, c2w, k, antialias=False)
    yy, xx = np.mgrid[0:60, 0:80]
    o, d, _ = camera_rays(c2w, k, xx.reshape(-1) + 0.5, yy.reshape(-1) + 0.5)
    _, ids = trace(scene, o, d)
    assert np.array_equal(out.hit.reshape(-1), ids)
    pinhole = render(scene, c2w, Intrinsics(80, 60, 45.0, 45.0, 40.3, 29.8), antialias=False)
    assert (pinhole.hit != out.hit).mean() > 0.02  # the distortion changes the picture


def test_phone_capture_loads_as_instant_ngp_with_the_world_rays(tmp_path):
    """Conventions end to end: the loader's rays of a frame, taken back to the world through
    the written similarity, are the rays the simulator rendered it with (OpenGL poses,
    colmap2nerf-style normalisation, distortion)."""
    from flynerf.ground.nerf.data import load_dataset
    from flynerf.ground.nerf.rays import image_rays

    scene = get_scene("monument")
    render_phone_dataset(scene, tmp_path, n=8, width=40, supersample=1, seed=3)
    body = json.loads((tmp_path / "transforms.json").read_text())
    assert body["aabb_scale"] == 16 and body["frames"][0]["file_path"].endswith(".jpg")
    ds = load_dataset(tmp_path, holdout_every=4)
    assert ds.fmt == "instant-ngp" and ds.unbounded_hint and ds.background is None
    assert ds.images.shape == (8, 30, 40, 3) and len(ds.test_idx) == 2
    k = ds.intrinsics[0]
    assert k.distortion == pytest.approx(PHONE_DISTORTION)
    cams = np.linalg.norm(ds.cam2world[:, :3, 3], axis=1)
    assert cams.mean() == pytest.approx(4.0, rel=1e-6)  # cameras 4 units from the origin
    m = np.asarray(body["flynerf_world_from_dataset"])
    truth = walk_poses(scene, 8, 7.5, seed=3)
    for i in (0, 5):
        o, d = image_rays(ds.cam2world[i], k)
        ow = o @ m[:3, :3].T + m[:3, 3]
        dw = d @ m[:3, :3].T
        dw /= np.linalg.norm(dw, axis=1, keepdims=True)
        yy, xx = np.mgrid[0:30, 0:40]
        so, sd, _ = camera_rays(truth[i], k, xx.reshape(-1) + 0.5, yy.reshape(-1) + 0.5)
        assert np.allclose(ow, so, atol=1e-4) and np.allclose(dw, sd, atol=1e-5)


def test_phone_capture_varies_exposure_and_keeps_frames_apart(tmp_path):
    render_phone_dataset("monument", tmp_path, n=6, width=32, supersample=1, noise_std=0.0, seed=1)
    from flynerf.ground.nerf.data import load_dataset

    ds = load_dataset(tmp_path)
    means = ds.images.reshape(6, -1).mean(1)
    assert means.std() > 0.005  # auto exposure: brightness differs from frame to frame
    pos = ds.cam2world[:, :3, 3]
    assert np.linalg.norm(pos[1:] - pos[:-1], axis=1).min() > 1.0  # a walk, not one spot


def test_a_walk_through_an_object_is_refused():
    with pytest.raises(ValueError, match="passes through an object of scene 'monument'"):
        walk_poses(get_scene("monument"), 20, 2.0)
