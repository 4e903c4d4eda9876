"""View coverage against hand-made geometry: a flat floor (z = 0) seen by cameras above it,
its depth maps computed exactly (distance along each pixel's ray to the plane)."""

import json

import numpy as np
import pytest

from flynerf.ground.nerf.rays import image_rays
from flynerf.ground.nerf.rays import project
from flynerf.ground.planner.coverage import CoverageConfig, ViewCoverage
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import Intrinsics

K = Intrinsics(40, 30, 30.0, 30.0, 20.0, 15.0)


def floor_depth(c2w, k=K):
    """Distance along each pixel's ray to the plane z = 0 (inf for rays that miss it)."""
    o, d = image_rays(c2w, k)
    t = -o[:, 2].astype(float) / np.where(d[:, 2] < -1e-9, d[:, 2], np.nan)
    return np.where(np.isfinite(t) & (t > 0), t, 1e6)


def down(x, y, z):
    return cam2world_from_yaw_pitch((x, y, z), 0.0, -89.9)


def survey(z=10.0):
    cams = [down(x, y, z) for x in (-2.0, 0.0, 2.0) for y in (-2.0, 0.0, 2.0)]
    return cams, [floor_depth(c).reshape(K.height, K.width) for c in cams]


def test_what_the_survey_saw_is_covered_and_what_it_did_not_is_not():
    cams, depths = survey()
    cov = ViewCoverage(cams, [K] * len(cams), depths)
    same = down(0.0, 0.0, 8.0)
    assert cov.fraction(same, K, floor_depth(same)) > 0.95
    away = down(40.0, 0.0, 8.0)  # floor 40 m off: never in any training frame
    assert cov.fraction(away, K, floor_depth(away)) == 0.0
    # half in, half out: a camera over the edge of what the survey saw
    edge = down(9.0, 0.0, 8.0)  # sees x in [3.7, 14.3]; two survey views see up to 8.7
    f = cov.fraction(edge, K, floor_depth(edge))
    assert 0.2 < f < 0.8


def test_a_much_closer_view_is_not_covered_by_distant_ones():
    cams, depths = survey(z=10.0)
    cov = ViewCoverage(cams, [K] * len(cams), depths, CoverageConfig(max_distance_ratio=2.0))
    close = down(0.0, 0.0, 3.0)  # the survey is > 3x farther from every point it sees
    assert cov.fraction(close, K, floor_depth(close)) == 0.0
    lenient = ViewCoverage(cams, [K] * len(cams), depths, CoverageConfig(max_distance_ratio=5.0))
    assert lenient.fraction(close, K, floor_depth(close)) > 0.95


def test_hidden_points_and_too_few_views_do_not_count():
    cams, depths = survey()
    occluded = [np.full_like(d, 2.0) for d in depths]  # something 2 m in front of every training view
    cov = ViewCoverage(cams, [K] * len(cams), occluded)
    c = down(0.0, 0.0, 8.0)
    assert cov.fraction(c, K, floor_depth(c)) == 0.0
    one = ViewCoverage(cams[:1], [K], depths[:1])
    c = down(-2.0, -2.0, 10.0)
    assert one.fraction(c, K, floor_depth(c)) == 0.0  # seen by one view: the default asks two
    assert ViewCoverage(cams[:1], [K], depths[:1], CoverageConfig(min_views=1)).fraction(c, K, floor_depth(c)) > 0.95


def test_an_angle_limit_leaves_a_view_from_another_direction_uncovered():
    """The survey looks straight down; a camera 40 degrees under the horizon sees floor the
    survey saw, but along rays 25-75 degrees off the survey's."""
    cams, depths = survey(z=10.0)
    oblique = cam2world_from_yaw_pitch((-4.0, 0.0, 4.0), 0.0, -40.0)  # looks at the floor near the origin
    depth = floor_depth(oblique)
    anywhere = ViewCoverage(cams, [K] * len(cams), depths)
    assert anywhere.fraction(oblique, K, depth) > 0.3
    strict = ViewCoverage(cams, [K] * len(cams), depths, CoverageConfig(max_angle_deg=30.0))
    assert strict.fraction(oblique, K, depth) < 0.2 * anywhere.fraction(oblique, K, depth)
    assert ViewCoverage(cams, [K] * len(cams), depths, CoverageConfig(max_angle_deg=80.0)).fraction(
        oblique, K, depth) == anywhere.fraction(oblique, K, depth)
    # straight down, near the survey: within the limit
    same = down(0.0, 0.0, 8.0)
    assert strict.fraction(same, K, floor_depth(same)) > 0.9
    # the candidate's direction is needed to apply it
    o, d = image_rays(same, K)
    with pytest.raises(ValueError, match="needs the candidate's centre"):
        strict.views_seeing(o + d * floor_depth(same)[:, None], floor_depth(same))
    with pytest.raises(ValueError, match=r"max_angle_deg must lie in \(0, 180\]"):
        CoverageConfig(max_angle_deg=0.0)


@pytest.mark.parametrize("cfg", [CoverageConfig(), CoverageConfig(max_angle_deg=30.0, max_distance_ratio=1.5)])
def test_the_compiled_test_is_the_numpy_reference(cfg):
    """Views of two cameras (one distorted, one half as wide), some occluded: every view's seen
    mask and pixel coordinates from the compiled pass are the NumPy reference's."""
    k2 = Intrinsics(20, 15, 15.0, 15.5, 10.0, 7.5, (-0.2, 0.05, 0.001, -0.002))
    cams, _ = survey()
    ks = [k2 if i % 2 else K for i in range(len(cams))]
    depths = [floor_depth(c, k).reshape(k.height, k.width) for c, k in zip(cams, ks)]
    depths[4] = np.full_like(depths[4], 2.0)  # one view hidden behind something
    cov = ViewCoverage(cams, ks, depths, cfg)
    total = 0
    for c in (down(0.5, 0.3, 8.0), cam2world_from_yaw_pitch((-4.0, 0.0, 4.0), 0.0, -40.0)):
        depth = floor_depth(c)
        o, d = image_rays(c, K)
        pts = o + d * depth[:, None]
        fast = list(cov.visible(pts, depth, c[:3, 3]))
        ref = list(cov.visible_reference(pts, depth, c[:3, 3]))
        total += sum(int(s.sum()) for _, s, _, _ in fast)
        for (i, s1, u1, v1), (j, s2, u2, v2) in zip(fast, ref, strict=True):
            assert i == j
            np.testing.assert_array_equal(s1, s2)
            np.testing.assert_allclose(u1, u2, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(v1, v2, rtol=1e-12, atol=1e-9)
    assert total > 100


def test_projection_inverts_the_rays_with_distortion():
    k = Intrinsics(40, 30, 30.0, 31.0, 19.0, 16.0, (-0.2, 0.05, 0.001, -0.002))
    c2w = cam2world_from_yaw_pitch((1.0, -2.0, 5.0), 30.0, -40.0)
    o, d = image_rays(c2w, k)
    pts = o.astype(float) + d.astype(float) * 7.0
    u, v, r, z = project(pts, c2w, k)
    yy, xx = np.mgrid[0 : k.height, 0 : k.width]
    np.testing.assert_allclose(u, xx.reshape(-1) + 0.5, atol=1e-3)
    np.testing.assert_allclose(v, yy.reshape(-1) + 0.5, atol=1e-3)
    np.testing.assert_allclose(r, 7.0, rtol=1e-5)


def test_bad_input_is_refused():
    cams, depths = survey()
    with pytest.raises(ValueError, match="one intrinsics and one depth map per view"):
        ViewCoverage(cams, [K], depths)
    with pytest.raises(ValueError, match="view 0: depth map of shape"):
        ViewCoverage(cams[:1], [K], [depths[0].T])
    cov = ViewCoverage(cams, [K] * len(cams), depths)
    with pytest.raises(ValueError, match="depth of 10 values for a 40x30 camera"):
        cov.fraction(cams[0], K, np.ones(10))


def test_quality_map_blends_coverage_into_the_evaluators_probability(tmp_path):
    """score_candidates with a real (untrained) NeRF and the package's evaluators through
    onnxruntime: quality = (1 - w) * probability + w * coverage, every column on disk; the
    evidence model scores beside the training views' evidence, and needs them."""
    from flynerf.ground.evaluator import Scorer
    from flynerf.ground.evaluator.evidence import ReferenceViews
    from flynerf.ground.evaluator.onnx_io import default_model_path, model_path
    from flynerf.ground.nerf.model import ModelConfig, NerfModel, SceneNorm
    from flynerf.ground.planner import CandidateConfig, candidate_grid
    from flynerf.ground.planner.quality import QualityMap, score_candidates

    model = NerfModel(ModelConfig(appearance=False), SceneNorm((0.0, 0.0, 0.0), 4.0, True), 1, None, res=16)
    cands = candidate_grid(CandidateConfig((-6, -6, 2), (6, 6, 8), 6.0, (0, 0, 0)), None)
    k = Intrinsics(32, 24, 24.0, 24.0, 16.0, 12.0)
    cams = [down(x, 0.0, 9.0) for x in (-3.0, 3.0)]
    cov = ViewCoverage.from_model(model, cams, [k, k])
    scorer = Scorer(model_path("paper"))
    with pytest.raises(ValueError, match="needs the training views' coverage"):
        score_candidates(model, scorer, cands, k, tmp_path / "q0", coverage_weight=0.5)
    with pytest.raises(ValueError, match=r"coverage_weight must lie in \[0, 1\]"):
        score_candidates(model, scorer, cands, k, tmp_path / "q0", coverage=cov, coverage_weight=1.5)
    q = score_candidates(model, scorer, cands, k, tmp_path / "q", coverage=cov, coverage_weight=0.25)
    rows = json.loads((tmp_path / "q" / "quality.json").read_text())["candidates"]
    assert len(rows) == len(cands) == len(q)
    for r, qi in zip(rows, q.quality):
        assert 0 <= r["coverage"] <= 1
        assert r["quality"] == pytest.approx(0.75 * r["probability"] + 0.25 * r["coverage"], abs=1e-6)
        assert qi == pytest.approx(r["quality"], abs=1e-6)
    loaded = QualityMap.load(tmp_path / "q")
    np.testing.assert_allclose(loaded.quality, q.quality, atol=1e-6)
    np.testing.assert_allclose(loaded.coverage, q.coverage, atol=1e-6)
    assert loaded.renders == q.renders and all((tmp_path / "q" / r).is_file() for r in q.renders)
    np.testing.assert_allclose(loaded.candidates.positions, cands.positions)
    alone = score_candidates(model, scorer, cands, k, tmp_path / "p")  # the paper's map
    assert alone.coverage is None and QualityMap.load(tmp_path / "p").coverage is None
    np.testing.assert_allclose(alone.quality, [r["probability"] for r in rows], atol=1e-5)
    evidence = Scorer(default_model_path())
    assert evidence.needs_evidence
    with pytest.raises(ValueError, match="needs the training views as references"):
        score_candidates(model, evidence, cands, k, tmp_path / "e0")
    refs = ReferenceViews.from_coverage(cov, [np.full((24, 32, 3), 0.5, np.float32)] * 2)
    e = score_candidates(model, evidence, cands, k, tmp_path / "e", references=refs)
    assert len(e) == len(cands) and np.all((e.probability >= 0) & (e.probability <= 1))
    np.testing.assert_allclose(e.quality, e.probability)


def test_mission_refuses_a_coverage_weight_outside_0_1():
    from flynerf.ground.mission.config import MissionConfig, preset

    with pytest.raises(ValueError, match=r"coverage_weight must lie in \[0, 1\]"):
        MissionConfig(coverage_weight=1.5)
    with pytest.raises(ValueError, match=r"coverage_max_angle_deg must lie in \(0, 180\]"):
        MissionConfig(coverage_max_angle_deg=-5.0)
    with pytest.raises(ValueError, match=r"threshold is a probability"):
        preset("quick", threshold=7)
    with pytest.raises(ValueError, match=r"max_jump must lie in \(0, 1\]"):
        MissionConfig(max_jump=0.0)
    assert preset("default", coverage_weight=0.0).coverage_weight == 0.0
    assert MissionConfig().coverage_weight is None  # the evaluator's own


def test_the_map_settings_left_to_the_evaluator_are_its_kinds_and_a_set_one_stays():
    from flynerf.ground.mission.config import MAP_BY_EVALUATOR, MissionConfig

    assert MissionConfig().for_evaluator("paper").coverage_weight == MAP_BY_EVALUATOR["paper"]["coverage_weight"]
    assert MissionConfig().for_evaluator("evidence").coverage_weight == MAP_BY_EVALUATOR["evidence"]["coverage_weight"]
    assert MissionConfig(coverage_weight=0.3).for_evaluator("evidence").coverage_weight == 0.3
    with pytest.raises(ValueError, match="unknown evaluator kind 'cnn'"):
        MissionConfig().for_evaluator("cnn")
