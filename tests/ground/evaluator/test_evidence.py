"""Evidence maps against hand-made geometry: a textured floor (z = 0) photographed by cameras
above it, its colours and depth computed exactly, and candidate renders that are right, drawn
wrong, placed at the wrong depth, or looking where no camera looked."""

import numpy as np
import pytest

from flynerf.ground.evaluator.evidence import (CHANNELS, Evidence, EvidenceConfig, ReferenceViews, model_input,
                                               nearest_camera)
from flynerf.ground.nerf.rays import image_rays
from flynerf.ground.planner.coverage import CoverageConfig, ViewCoverage
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import Intrinsics

K = Intrinsics(48, 36, 36.0, 36.0, 24.0, 18.0)


def floor(c2w, k=K, depth_scale=1.0):
    """(colour (H, W, 3), depth (H, W)) of the floor seen from ``c2w``: a smooth two-colour
    pattern, sky grey where a ray misses it."""
    o, d = image_rays(c2w, k)
    t = -o[:, 2].astype(float) / np.where(d[:, 2] < -1e-9, d[:, 2], np.nan)
    hit = np.isfinite(t) & (t > 0)
    t = np.where(hit, t, 1e6)
    p = o + d * t[:, None]
    rgb = np.stack([0.5 + 0.4 * np.sin(p[:, 0] * 1.3), 0.5 + 0.4 * np.cos(p[:, 1] * 1.1),
                    0.5 + 0.2 * np.sin((p[:, 0] + p[:, 1]) * 0.7)], -1)
    rgb = np.where(hit[:, None], rgb, 0.6)
    return rgb.reshape(k.height, k.width, 3).astype(np.float32), (t * depth_scale).reshape(k.height, k.width)


def down(x, y, z):
    return cam2world_from_yaw_pitch((x, y, z), 0.0, -89.9)


@pytest.fixture(scope="module")
def refs():
    cams = [down(x, y, 10.0) for x in (-2.0, 0.0, 2.0) for y in (-2.0, 0.0, 2.0)]
    shots = [floor(c) for c in cams]
    cov = ViewCoverage(cams, [K] * len(cams), [d for _, d in shots])
    return ReferenceViews(cov, [im for im, _ in shots])


def evidence(refs, c2w, rgb, depth):
    return refs.evidence(c2w, K, rgb, depth, np.ones(depth.shape))


def test_a_right_render_agrees_with_the_cameras(refs):
    c = down(0.5, 0.3, 8.0)
    rgb, depth = floor(c)
    ev = evidence(refs, c, rgb, depth)
    s = ev.summary()
    assert s["coverage"] > 0.95 and s["unseen"] < 0.05
    assert s["err"] < 0.01 and s["spread"] < 0.01


def test_a_wrongly_drawn_region_shows_in_the_error_where_it_is(refs):
    c = down(0.5, 0.3, 8.0)
    rgb, depth = floor(c)
    bad = rgb.copy()
    bad[:, :16] = 1.0 - bad[:, :16]  # the left third drawn wrong, at the right depth
    ev = evidence(refs, c, bad, depth)
    assert ev.err[:, :16].mean() > 0.2 > 0.01 > ev.err[:, 16:].mean()
    assert ev.spread.mean() < 0.01  # the cameras still agree with each other: the geometry is right


def test_a_wrong_depth_makes_the_cameras_disagree(refs):
    c = down(0.5, 0.3, 8.0)
    rgb, depth = floor(c)
    right = evidence(refs, c, rgb, depth)
    wrong_geometry = ViewCoverage(refs.coverage.cams, refs.coverage.intrinsics, [d * 0.7 for d in refs.coverage.depths])
    wrong = ReferenceViews(wrong_geometry, refs.images).evidence(c, K, rgb, depth * 0.7, np.ones(depth.shape))
    assert wrong.summary()["spread"] > 5 * max(right.summary()["spread"], 1e-3)
    assert wrong.summary()["err"] > 5 * max(right.summary()["err"], 1e-3)


def test_where_no_camera_looked_nothing_is_known(refs):
    c = down(40.0, 0.0, 8.0)
    rgb, depth = floor(c)
    ev = evidence(refs, c, rgb, depth)
    assert ev.summary()["unseen"] == 1.0 and ev.summary()["coverage"] == 0.0
    assert ev.summary()["err"] == 1.0  # no evidence reads as the worst, not as perfect


def test_an_exposure_change_of_a_camera_is_not_an_error(refs):
    dark = ReferenceViews(refs.coverage, [im * 0.7 for im in refs.images])
    c = down(0.5, 0.3, 8.0)
    rgb, depth = floor(c)
    assert evidence(dark, c, rgb, depth).summary()["err"] < 0.01
    raw = ReferenceViews(refs.coverage, [im * 0.7 for im in refs.images], EvidenceConfig(match_exposure=False))
    assert evidence(raw, c, rgb, depth).summary()["err"] > 0.1


@pytest.mark.parametrize("cfg", [EvidenceConfig(), EvidenceConfig(match_exposure=False),
                                 EvidenceConfig(coverage=CoverageConfig(max_angle_deg=20.0), min_shared_px=5)])
def test_the_compiled_evidence_is_the_numpy_reference(refs, cfg):
    """References of two sizes (one half as wide), darker and brighter ones, a wrongly drawn
    render and an oblique one: the compiled pass and the NumPy reference give the same maps."""
    small = K.scaled(0.5)
    cams = refs.coverage.cams
    ks = [small if i % 3 == 0 else K for i in range(len(cams))]
    shots = [floor(c, k) for c, k in zip(cams, ks)]
    cov = ViewCoverage(cams, ks, [d for _, d in shots])
    mixed = ReferenceViews(ViewCoverage(cams, ks, cov.depths, cfg.coverage),
                           [im * (0.6 + 0.1 * i) for i, (im, _) in enumerate(shots)], cfg)
    for c in (down(0.5, 0.3, 8.0), cam2world_from_yaw_pitch((-3.0, 0.5, 5.0), 10.0, -50.0)):
        rgb, depth = floor(c)
        rgb[5:15, 10:30] = 0.1  # a wrongly drawn patch
        a = mixed.evidence(c, K, rgb, depth, np.ones(depth.shape))
        b = mixed.evidence_reference(c, K, rgb, depth, np.ones(depth.shape))
        assert a.seen.max() >= 2
        np.testing.assert_array_equal(a.seen, b.seen)
        np.testing.assert_allclose(a.err, b.err, atol=1e-9)
        np.testing.assert_allclose(a.spread, b.spread, atol=1e-9)


def test_the_stack_and_the_model_input_keep_the_maps_in_range():
    ev = Evidence(np.full((4, 5), 0.1), np.full((4, 5), 0.5), np.full((4, 5), 300), np.full((4, 5), 0.5))
    st = ev.stack()
    assert st.shape == (4, 5, len(CHANNELS)) and st.dtype == np.uint8
    assert st[0, 0, 2] == 255  # the count clipped
    x = model_input(np.zeros((1, 4, 5, 3), np.uint8), st[None])
    assert x.shape == (1, 4, 5, 7) and x.min() >= 0 and x.max() <= 1
    assert x[0, 0, 0, 3] == pytest.approx(0.4, abs=0.01)  # an error of 0.1 is 0.4 of its 0.25 range
    with pytest.raises(ValueError, match="uint8"):
        model_input(np.zeros((1, 4, 5, 3)), st[None])
    with pytest.raises(ValueError, match=r"\(N, H, W, 3\)"):
        model_input(np.zeros((1, 4, 6, 3), np.uint8), st[None])


def test_nearest_camera_is_the_closest_centre_and_its_angle():
    cams = [down(0, 0, 10), cam2world_from_yaw_pitch((5, 0, 10), 0.0, 0.0)]
    d, a = nearest_camera(down(0, 0, 7), cams)
    assert d == pytest.approx(3.0) and a == pytest.approx(0.0, abs=1e-6)
    d, a = nearest_camera(down(5, 0, 9), cams)
    assert d == pytest.approx(1.0) and a == pytest.approx(89.9, abs=0.01)


def test_references_must_match_their_cameras(refs):
    with pytest.raises(ValueError, match="one image per reference"):
        ReferenceViews(refs.coverage, refs.images[:2])
    with pytest.raises(ValueError, match="reference 0: image of shape"):
        ReferenceViews(refs.coverage, [np.zeros((10, 10, 3))] * len(refs.images))
