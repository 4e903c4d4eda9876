import json

import numpy as np
import pytest

from flynerf.ground.planner import (Budget, CandidateConfig, FilterConfig, LegChecker, OccupancyMap, candidate_grid,
                                    plan_route, qgc_plan, select_poses, spatial_filter, farthest_point)
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import CapturePose


def lattice(value=0.9, shape=(6, 6, 3)):
    return np.full(shape, value, float)


# -- filter


def test_smooth_low_region_is_kept():
    g = lattice()
    g[0:3, 0:3, :] = 0.3  # a smooth corner of low quality
    r = spatial_filter(g)
    assert r.n_regions == 1
    assert r.low[0:2, 0:2, :].all()
    assert not r.low[4:, 4:, :].any()


def test_single_low_outlier_is_disregarded():
    g = lattice()
    g[3, 3, 1] = 0.05  # a render from inside an object
    r = spatial_filter(g)
    assert r.outlier[3, 3, 1] and not r.low.any() and r.n_regions == 0


def test_high_outlier_inside_a_low_region_does_not_split_it():
    g = lattice()
    g[0:4, 0:4, :] = 0.2
    g[1, 1, 1] = 0.95
    r = spatial_filter(g)
    assert r.outlier[1, 1, 1] and not r.low[1, 1, 1]
    assert r.n_regions == 1 and r.low[2, 2, 1]


def test_small_regions_and_missing_candidates():
    g = lattice()
    g[3:6, 3:6, :] = 0.5
    g[0, 0, 0] = np.nan
    r = spatial_filter(g)
    k = int(r.low.sum())
    assert r.n_regions == 1 and k >= 8
    assert not r.low[0, 0, 0] and np.isnan(r.smoothed[0, 0, 0])
    assert spatial_filter(g, FilterConfig(min_region=k + 1)).n_regions == 0
    assert spatial_filter(g, FilterConfig(threshold=0.4)).n_regions == 0


def test_filter_rejects_bad_input():
    with pytest.raises(ValueError, match="3-D"):
        spatial_filter(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        spatial_filter(lattice(1.5))


# -- occupancy


def box_map():
    occ = np.zeros((20, 20, 10), bool)
    occ[8:12, 8:12, 0:6] = True  # a 2 m x 2 m x 3 m block in the middle, cells of 0.5 m
    return OccupancyMap.from_occupied((-5, -5, 0), 0.5, occ)


def test_occupancy_clearance_and_segments():
    m = box_map()
    centre = m.lo + 0.5 * np.array([9.5, 9.5, 2])
    assert m.clearance([centre])[0] == 0
    assert m.clearance([[-4.75, -4.75, 0.0]])[0] > 4
    assert m.clearance([[100, 0, 0]])[0] == 0  # outside the map: no clearance
    assert not m.segment_free([-4, 0, 1], [4, 0, 1], 0.5)
    assert m.segment_free([-4, 0, 4.5], [4, 0, 4.5], 0.5)


def test_the_maps_faces_are_inside_it_and_beyond_them_is_not():
    m = OccupancyMap.from_density(lambda p: np.zeros(len(p), np.float32), (-4, -4, 0), (4, 4, 4), cell_m=0.5)
    assert m.occupied.shape == (16, 16, 8) and not m.occupied.any()
    faces = [[4, 4, 4], [-4, -4, 0], [4, 0, 2], [0, 4, 2], [0, 0, 4]]
    assert np.all(m.clearance(faces) == np.inf)
    idx, inside = m.cells(faces)
    assert inside.all() and idx.max(axis=0).tolist() == [15, 15, 7]
    assert not m.cells([[4.01, 0, 2], [0, -4.01, 2], [0, 0, 4.3]])[1].any()
    c = candidate_grid(CandidateConfig(lo=(-4, -4, 0), hi=(4, 4, 4), increment_m=2.0, min_alt_m=0.0,
                                       look_at=(0, 0, 2)), m)
    assert c.rejected["inside or near the NeRF's occupancy"] == 0
    assert c.positions.max(axis=0).tolist() == [4, 4, 4]
    assert len(c) + c.rejected["too close to the look-at point"] == 5 * 5 * 3


def test_occupancy_from_density_finds_a_sphere():
    def alpha(p):
        return (np.linalg.norm(p - np.array([0, 0, 2.0]), axis=1) < 1.0).astype(np.float32)

    m = OccupancyMap.from_density(alpha, (-4, -4, 0), (4, 4, 4), cell_m=0.5)
    assert m.occupied.sum() > 10
    assert m.clearance([[0, 0, 2]])[0] == 0 and m.clearance([[3.5, 3.5, 3.5]])[0] > 1.5
    with pytest.raises(ValueError):
        OccupancyMap.from_density(alpha, (0, 0, 0), (0, 1, 1))


# -- candidates


def test_candidate_grid_faces_look_at_and_avoids_occupancy():
    m = box_map()
    cfg = CandidateConfig(lo=(-5, -5, 0), hi=(5, 5, 5), increment_m=1.0, look_at=(0, 0, 1), min_alt_m=1.0,
                          clearance_m=1.0)
    c = candidate_grid(cfg, m)
    assert len(c) > 50 and c.positions[:, 2].min() >= 1.0
    assert m.is_free(c.positions, 1.0).all()
    assert c.rejected["inside or near the NeRF's occupancy"] > 0
    for p, pose in list(zip(c.positions, c.poses))[:20]:
        fwd = cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)[:3, 2]  # OpenCV +z
        v = np.array([0, 0, 1]) - p
        assert np.dot(fwd, v / np.linalg.norm(v)) > 0.999
    g = c.grid(np.arange(len(c)))
    assert g.shape == c.shape and np.nansum(~np.isnan(g)) == len(c)
    with pytest.raises(ValueError, match="empty"):
        candidate_grid(CandidateConfig(lo=(0, 0, 5), hi=(1, 1, 6), min_alt_m=10), None)


# -- selection and route


def test_select_poses_shares_the_budget_among_regions():
    pos = np.array([[i, 0, 2] for i in range(10)] + [[0, 20 + i, 2] for i in range(2)], float)
    probs = np.array([0.3] * 10 + [0.1, 0.2])
    region = np.array([1] * 10 + [2] * 2)
    sel = select_poses(probs, region, pos, 6)
    assert len(sel) == 6
    assert 10 in sel  # the worst region's lowest-probability candidate
    assert sum(1 for i in sel if i < 10) >= 4  # the larger region gets the larger share
    assert select_poses(probs, np.zeros(12, int), pos, 6) == []


def test_selection_takes_the_worst_first_and_spreads_them():
    pos = np.array([[i, 0, 2] for i in range(10)], float)
    probs = np.array([0.1, 0.15, 0.2, 0.6, 0.6, 0.6, 0.6, 0.6, 0.3, 0.6])
    sel = select_poses(probs, np.ones(10, int), pos, 3, min_spacing_m=3.0)
    assert sel[0] == 0 and 8 in sel  # worst, then the next worst far enough from it
    assert all(abs(pos[a, 0] - pos[b, 0]) >= 3 for a in sel for b in sel if a != b)
    assert len(select_poses(probs, np.ones(10, int), pos, 10, min_spacing_m=50.0)) == 10  # spacing relaxes


def test_hybrid_selection_fills_the_worst_then_goes_where_no_camera_was():
    # a line of candidates 0..19 m, cameras at x = 0; one low region at x = 8..11, 11 the worst
    pos = np.array([[x, 0.0, 4.0] for x in range(20)], float)
    probs = np.full(20, 0.9)
    probs[8:12] = [0.3, 0.2, 0.1, 0.05]
    region = np.zeros(20, int)
    region[8:12] = 1
    cams = np.array([[0.0, 0, 4]])
    sel = select_poses(probs, region, pos, 4, min_spacing_m=2.0, within="hybrid", cameras=cams, share=0.5)
    assert sel[:2] == [11, 9]  # 'worst', 2 m apart
    assert sel[2:] == [19, 4]  # then farthest from the cameras and those chosen: 19, then 4 (4 m from 0 and 9)
    # share 1 is 'worst' alone; share 0 is farthest point over the allowed candidates
    worst = select_poses(probs, region, pos, 3, 2.0)
    assert select_poses(probs, region, pos, 3, 2.0, "hybrid", cams, share=1.0) == worst
    assert select_poses(probs, region, pos, 3, 2.0, "hybrid", cams, share=0.0) == farthest_point(pos, 3, cams)
    allowed = pos[:, 0] < 15  # beyond 15 m no leg reaches
    sel = select_poses(probs, region, pos, 3, 2.0, "hybrid", cams, share=0.34, allowed=allowed)
    assert sel[:2] == [11, 5] and max(pos[sel, 0]) < 15  # one 'worst', then farthest among the allowed
    assert select_poses(probs, np.zeros(20, int), pos, 3, within="hybrid", cameras=cams) == []  # no low region
    with pytest.raises(ValueError, match="share must lie in"):
        select_poses(probs, region, pos, 3, within="hybrid", share=2.0)
    with pytest.raises(ValueError, match="one flag per candidate"):
        select_poses(probs, region, pos, 3, within="hybrid", allowed=[True, False])


def test_farthest_point_starts_away_from_the_cameras_and_spreads():
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [10, 0, 0], [5, 0, 0]])
    assert farthest_point(pos, 3, cameras=[[0.0, 0, 0]]) == [2, 3, 1]
    assert farthest_point(pos, 2, cameras=[[0.0, 0, 0]], weights=[0, 0, 0.1, 1]) == [3, 2]
    assert farthest_point(pos, 9) == [0, 2, 3, 1]  # no cameras: the first (weights tie), then away; at most all
    assert farthest_point(pos, 2, weights=[0, 0, 1, 0.5]) == [2, 3]


def poses_ring(n=12, r=8.0, z=3.0, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.permutation(np.linspace(0, 2 * np.pi, n, endpoint=False))
    return [CapturePose((float(r * np.cos(t)), float(r * np.sin(t)), z), 0.0, -10.0) for t in a]


def test_two_opt_beats_subsequent_and_keeps_legs_clear():
    poses = poses_ring()
    legs = LegChecker(None, np.array([[-20, -20, 0], [20, 20, 15]], float))
    probs = np.full(len(poses), 0.3)
    r2 = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=20))
    rs = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=20), order="subsequent")
    assert len(r2.captures) == len(rs.captures) == len(poses)
    assert r2.path_m < rs.path_m
    assert r2.path_m < 2 * np.pi * 8 * 1.15  # about once round the ring
    with pytest.raises(ValueError):
        plan_route((0, 0, 3), poses, probs, legs, order="random")


def test_blocked_leg_goes_over_the_top_with_transit_waypoints():
    m = box_map()
    legs = LegChecker(m, np.array([[-5, -5, 0], [5, 5, 5]], float), margin_m=0.5, transit_alt_m=4.5)
    poses = [CapturePose((-4.0, 0.0, 1.0), 90.0, 0.0), CapturePose((4.0, 0.0, 1.0), -90.0, 0.0)]
    r = plan_route((-4, -4, 1), poses, np.array([0.2, 0.3]), legs, Budget(max_poses=5))
    assert len(r.captures) == 2
    transit = [p for p in r.poses if not p.capture]
    assert len(transit) == 2 and all(p.position_m[2] == 4.5 for p in transit)
    pts = [np.array([-4, -4, 1.0])] + [np.array(p.position_m) for p in r.poses]
    assert all(legs.straight(pts[i], pts[i + 1]) for i in range(len(pts) - 1))


def wall_map(door=True):
    """A wall across the volume (x = 0), floor to ceiling, with a doorway near y = -3 (or none)."""
    occ = np.zeros((20, 20, 10), bool)
    occ[9:11, :, :] = True
    if door:
        occ[9:11, 1:8, 0:7] = False
    return OccupancyMap.from_occupied((-5, -5, 0), 0.5, occ)


def test_a_leg_through_a_wall_goes_round_by_the_free_cells_in_clear_straight_pieces():
    legs = LegChecker(wall_map(), np.array([[-5, -5, 0], [5, 5, 5]], float), margin_m=0.5, transit_alt_m=4.5)
    a, b = np.array([-3.0, 3.0, 1.5]), np.array([3.0, 3.0, 1.5])
    assert not legs.straight(a, b)  # through the wall, and nothing over it
    way = legs.path(a, b)
    assert way is not None and np.allclose(way[-1], b)
    pts = [a] + way
    assert all(legs.straight(pts[i], pts[i + 1]) for i in range(len(pts) - 1))
    assert 2 <= len(way) <= 4  # cut down to a few turns, not one waypoint per cell
    assert any(-4.5 < p[1] < -1.0 for p in way)  # by the doorway
    assert legs.cost(a, b) < 16.0  # about the way round (2 x 6.7 m), not a detour
    assert legs.reachable(a, [b, [3.0, -3.0, 3.0]]).all()
    # two captures either side of the wall: the route flies both, by the doorway
    poses = [CapturePose(tuple(b), 90.0, 0.0), CapturePose((-3.0, -4.0, 1.5), 0.0, 0.0)]
    r = plan_route(a, poses, np.array([0.2, 0.3]), legs, Budget(max_poses=5))
    assert sorted(r.captures) == [0, 1] and "no clear leg" not in r.dropped
    flown = [a] + [np.array(p.position_m) for p in r.poses]
    assert all(legs.straight(flown[i], flown[i + 1]) for i in range(len(flown) - 1))


def test_a_pocket_no_leg_reaches_is_not_reachable_and_is_dropped():
    legs = LegChecker(wall_map(door=False), np.array([[-5, -5, 0], [5, 5, 5]], float), margin_m=0.5, transit_alt_m=4.5)
    a, b = np.array([-3.0, 3.0, 1.5]), np.array([3.0, 3.0, 1.5])
    assert legs.path(a, b) is None and not np.isfinite(legs.cost(a, b))
    assert list(legs.reachable(a, [b, [-3.0, -3.0, 3.0], [0.0, 0.0, 2.0]])) == [False, True, False]  # (in the wall)
    r = plan_route(a, [CapturePose(tuple(b), 90.0, 0.0), CapturePose((-3.0, -3.0, 3.0), 0.0, 0.0)],
                   np.array([0.2, 0.3]), legs, Budget(max_poses=5))
    assert r.captures == [1] and r.dropped["no clear leg"] == 1


def test_budget_and_geofence_drop_poses():
    poses = poses_ring(10) + [CapturePose((50.0, 0.0, 3.0), 0.0, 0.0)]
    legs = LegChecker(None, np.array([[-20, -20, 0], [20, 20, 15]], float))
    probs = np.linspace(0.1, 0.6, len(poses))
    r = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=4))
    assert len(r.captures) == 4 and r.dropped["outside the geofence"] == 1
    assert set(r.captures) == {0, 1, 2, 3}  # the lowest-probability ones
    r = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=10, max_path_m=20))
    assert r.path_m <= 20 and r.dropped["over the path/battery budget"] > 0
    r = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=10, battery_pct=26))  # 1% above the reserve
    assert r.captures == [] and r.dropped["over the path/battery budget"] == 10
    full = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=10))
    low = plan_route((8, 0, 3), poses, probs, legs, Budget(max_poses=10, battery_pct=29))
    assert len(full.captures) == 10 and 0 < len(low.captures) < 10
    assert Budget().energy.pct(low.flight_s, low.path_m) <= 4.0  # within the 4% above the reserve


def test_qgc_plan_structure():
    poses = [CapturePose((10.0, 0.0, 5.0), 90.0, -20.0), CapturePose((10.0, 0.0, 9.0), 90.0, 0.0, capture=False)]
    home = (47.0, 8.0, 400.0)
    plan = qgc_plan(poses, home, 3.0, geofence=[[-16, -16, 0], [16, 16, 14]])
    json.dumps(plan)
    cmds = [it["command"] for it in plan["mission"]["items"]]
    assert cmds == [22, 16, 205, 2000, 16, 20]
    wp = plan["mission"]["items"][1]["params"]
    assert wp[4] == pytest.approx(47.0, abs=1e-6)  # 10 m east: same latitude
    assert wp[5] > 8.0 and wp[6] == pytest.approx(5.0)
    assert len(plan["geoFence"]["polygons"][0]["polygon"]) == 4
