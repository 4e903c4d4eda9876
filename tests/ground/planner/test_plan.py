"""The plan as a pure function of the files: a quality map, its low regions, the occupancy and
the drone's position -> a Plan, with no NeRF trained; and every artifact's round trip on disk."""

import numpy as np
import pytest

from flynerf.ground.mission.config import MissionConfig
from flynerf.ground.planner import (CandidateConfig, Candidates, LowRegions, OccupancyMap, Plan, PlanError, QualityMap,
                                    candidate_grid, low_regions, plan)

CFG = MissionConfig(geofence_lo=(-12.0, -12.0, 1.5), geofence_hi=(12.0, 12.0, 14.0), max_extra=6)


def _map(worst_corner=True):
    """A 4 m lattice; the candidates near (8, 8) at 2-6 m are bad (0.1), the rest good (0.9)."""
    cands = candidate_grid(CandidateConfig(CFG.geofence_lo, CFG.geofence_hi, 4.0, (0.0, 0.0, 0.0)), None)
    bad = (np.linalg.norm(cands.positions[:, :2] - 8.0, axis=1) < 6) & (cands.positions[:, 2] < 7)
    q = np.where(bad & worst_corner, 0.1, 0.9)
    return QualityMap(cands, q, q, tuple(f"renders/cand_{i:04d}.png" for i in range(len(cands)))), bad


def test_the_plan_goes_to_the_low_region_from_the_drones_position_without_a_nerf():
    qmap, bad = _map()
    low = low_regions(qmap.candidates, qmap.quality, CFG)
    assert low.n_regions == 1 and set(np.flatnonzero(low.low)) <= set(np.flatnonzero(bad))
    start = np.array([-10.0, -10.0, 2.0])
    p = plan(qmap, low, None, start, np.zeros((0, 3)), CFG)
    assert 1 <= len(p.captured) <= CFG.max_extra and np.array_equal(p.start, start)
    # 'hybrid': three quarters of the budget (rounded: 4 of 6) from the low region, the rest anywhere
    in_region = [i for i in p.captured if low.region[i] > 0]
    assert len(in_region) == round(0.75 * CFG.max_extra) and p.reachable.all()
    assert p.path_m > 0 and p.flight_s > 0 and p.path_m_other is not None
    assert p.path_m <= p.path_m_other + 1e-6  # 2-opt is never longer than the paper's order here
    worst = plan(qmap, low, None, start, np.zeros((0, 3)), MissionConfig(**{**CFG.__dict__, "selection": "worst"}))
    assert all(low.region[i] > 0 for i in worst.captured)


def test_a_map_with_nothing_low_or_out_of_reach_is_a_plan_error():
    qmap, _ = _map(worst_corner=False)
    low = low_regions(qmap.candidates, qmap.quality, CFG)
    with pytest.raises(PlanError, match="no low-quality region survived the filter"):
        plan(qmap, low, None, [0.0, 0.0, 2.0], np.zeros((0, 3)), CFG)
    qmap, _ = _map()
    low = low_regions(qmap.candidates, qmap.quality, CFG)
    walled = OccupancyMap.from_occupied((-12.0, -12.0, 0.0), 1.0, np.zeros((25, 25, 15), bool))
    occ = walled.occupied.copy()
    occ[15, :, :] = True  # a wall at x = 3 from floor to ceiling: the low corner is out of reach
    with pytest.raises(PlanError, match="low candidates lie where no leg from the drone reaches"):
        plan(qmap, low, OccupancyMap.from_occupied(walled.lo, 1.0, occ), [-10.0, -10.0, 2.0], np.zeros((0, 3)), CFG)


def test_every_artifact_reads_back_as_it_was_saved(tmp_path):
    qmap, _ = _map()
    low = low_regions(qmap.candidates, qmap.quality, CFG)
    p = plan(qmap, low, None, [-10.0, -10.0, 2.0], np.zeros((0, 3)), CFG)
    occ = OccupancyMap.from_occupied((-12.0, -12.0, 0.0), 0.5, np.random.default_rng(0).random((8, 8, 4)) > 0.8)
    for a in (qmap.candidates, low, p, occ):
        a.save(tmp_path)
    qmap.save(tmp_path / "quality")
    c = Candidates.load(tmp_path)
    np.testing.assert_allclose(c.positions, qmap.candidates.positions)
    assert c.shape == qmap.candidates.shape and np.array_equal(c.index, qmap.candidates.index)
    q = QualityMap.load(tmp_path / "quality")
    np.testing.assert_allclose(q.quality, qmap.quality)
    assert q.renders == qmap.renders and q.coverage is None
    lr = LowRegions.load(tmp_path)
    assert np.array_equal(lr.region, low.region) and lr.summary() == low.summary()
    pl = Plan.load(tmp_path)
    assert pl.captured == p.captured and pl.summary() == p.summary()
    assert [w.to_dict() for w in pl.poses] == [w.to_dict() for w in p.poses]
    o = OccupancyMap.load(tmp_path)
    assert np.array_equal(o.occupied, occ.occupied) and o.cell_m == 0.5


def test_a_keep_out_box_takes_the_low_region_out_of_the_plan():
    """``keep_out`` boxes are occupied cells for the planner: no capture and no leg enters one
    (the drone refuses such a plan anyway); a box that is not one is refused by the config."""
    from flynerf.ground.mission.config import keep_out_boxes

    qmap, bad = _map()
    low = low_regions(qmap.candidates, qmap.quality, CFG)
    free = OccupancyMap.from_occupied((-12.0, -12.0, 0.0), 1.0, np.zeros((25, 25, 15), bool))
    cfg = MissionConfig(**{**CFG.__dict__, "keep_out": (3.0, 3.0, 0.0, 12.0, 12.0, 14.0)})
    occ = free.with_boxes(keep_out_boxes(cfg.keep_out))
    assert occ.occupied.sum() > 0 and not free.occupied.any()
    with pytest.raises(PlanError):  # the low corner lies inside the box: nothing of it is reachable
        plan(qmap, low, occ, [-10.0, -10.0, 2.0], np.zeros((0, 3)), cfg)
    cfg = MissionConfig(**{**CFG.__dict__, "keep_out": (-12.0, -12.0, 0.0, -4.0, 12.0, 14.0)})
    p = plan(qmap, low, free.with_boxes(keep_out_boxes(cfg.keep_out)), [0.0, 0.0, 3.0], np.zeros((0, 3)), cfg)
    assert all(qmap.candidates.positions[i][0] > -4.0 + cfg.clearance_m for i in p.captured)
    for bad_box in ((0.0, 0.0, 0.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0, 1.0, 1.0)):
        with pytest.raises(ValueError, match="keep_out takes boxes of six numbers"):
            MissionConfig(keep_out=bad_box)
