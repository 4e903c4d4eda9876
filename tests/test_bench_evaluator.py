"""``flynerf bench evaluator --missions``' lattice figures: a quality map blended with view
coverage, judged against the truth on every candidate, and what the mission's spatial filter
keeps of it."""

import numpy as np

from flynerf.bench.evaluator import BLEND_WEIGHTS, blend_figures, lattice_mean
from flynerf.ground.mission.config import MissionConfig
from flynerf.ground.planner import CandidateConfig, candidate_grid

CFG = MissionConfig(geofence_lo=(-12.0, -12.0, 1.5), geofence_hi=(12.0, 12.0, 14.0))


def _lattice():
    """A 4 m lattice whose true PSNR falls smoothly towards the (8, 8) corner at 2 m."""
    cands = candidate_grid(CandidateConfig(CFG.geofence_lo, CFG.geofence_hi, 4.0, (0.0, 0.0, 0.0)), None)
    d = np.linalg.norm(cands.positions - [8.0, 8.0, 2.0], axis=1)
    psnr = 14.0 + 0.6 * d
    return cands, psnr, (psnr >= 20.0).astype(int)


def test_a_map_that_knows_the_truth_ranks_it_and_leaves_the_filter_a_region():
    cands, psnr, y = _lattice()
    prob = 1 / (1 + np.exp(-(psnr - 20.0)))  # calibrated to the truth: smooth, near 0 in the corner
    cov = np.random.default_rng(0).uniform(size=len(cands))  # coverage that knows nothing
    f = blend_figures(prob, cov, psnr, y, cands, CFG)
    assert list(f) == [f"{w:g}" for w in BLEND_WEIGHTS]
    assert f["0"]["spearman_psnr"] == 1.0 and f["0"]["roc_auc"] == 1.0
    assert f["0"]["regions"] >= 1 and 0 < f["0"]["low_kept"] == f["0"]["kept_truly_low"] <= f["0"]["truly_low"]
    # the more of the noise blended in, the worse it ranks; coverage alone ranks at chance
    rho = [f[f"{w:g}"]["spearman_psnr"] for w in BLEND_WEIGHTS]
    assert rho == sorted(rho, reverse=True) and abs(rho[-1]) < 0.3


def test_a_map_the_filter_calls_abrupt_everywhere_plans_nothing_and_the_mean_counts_it():
    cands, psnr, y = _lattice()
    # the right ranking, but every low candidate alone among high neighbours: a checkerboard of 0 and 1
    checker = (cands.index.sum(axis=1) % 2).astype(float)
    prob = np.where(psnr < 20.0, checker, 1.0)
    cov = np.ones(len(cands))
    f = blend_figures(prob, cov, psnr, y, cands, CFG)
    assert f["0"]["below_threshold"] > 0 and f["0"]["regions"] == 0 and f["0"]["outliers_disregarded"] > 0
    # without the jump rule the same map keeps truly low candidates (a checkerboard is one region)
    free = f["0"]["by_max_jump"]["1"]
    assert free["regions"] >= 1 and 0 < free["kept_truly_low"] <= f["0"]["truly_low"]
    assert f["1"]["below_threshold"] == 0 and f["1"]["regions"] == 0 and f["1"]["spearman_psnr"] is None  # flat
    good = blend_figures(1 / (1 + np.exp(-(psnr - 20.0))), cov, psnr, y, cands, CFG)
    m = lattice_mean([{"x": f}, {"x": good}])
    assert m["x"]["0"]["no_region"] == 1 and m["x"]["1"]["no_region"] == 2
    assert m["x"]["0"]["spearman_psnr"] == round((f["0"]["spearman_psnr"] + 1.0) / 2, 4)
    assert m["x"]["1"]["spearman_psnr"] == good["1"]["spearman_psnr"] is None  # flat twice: no mean
