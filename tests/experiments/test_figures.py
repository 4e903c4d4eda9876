"""The report's per-altitude table, headline comparisons and where the worst views go wrong,
on hand-made numbers and images."""

import numpy as np
import pytest

from flynerf.experiments.figures import by_altitude, headline, worst_far_error
from flynerf.experiments.heldout import far_error
from flynerf.ground.mission.report import flight_warnings


def test_bands_split_the_altitude_range_and_average_each_model():
    z = [2.0, 3.0, 6.0, 9.0, 14.0]
    rows = by_altitude(z, {"I": [10, 12, 20, 30, 40], "II": [20, 22, 20, 30, 30]}, bands=3)
    assert [(r["lo_m"], r["hi_m"], r["n"]) for r in rows] == [(2.0, 6.0, 2), (6.0, 10.0, 2), (10.0, 14.0, 1)]
    assert rows[0]["I"] == 11.0 and rows[0]["II"] == 21.0
    assert rows[1]["I"] == 25.0 and rows[2]["II"] == 30.0  # the top altitude belongs to the top band


def test_empty_bands_are_left_out_and_bad_input_is_refused():
    rows = by_altitude([2.0, 2.5, 14.0], {"I": [1, 2, 3]}, bands=4)
    assert [r["n"] for r in rows] == [2, 1]
    assert by_altitude([], {"I": []}) == []
    with pytest.raises(ValueError, match="2 PSNRs for 3 poses"):
        by_altitude([1.0, 2.0, 3.0], {"II": [1.0, 2.0]})
    with pytest.raises(ValueError, match="bands"):
        by_altitude([1.0], {"I": [1.0]}, bands=0)


def test_the_headline_is_flight_II_against_flight_I_and_each_baseline_that_ran():
    numbers = {"psnr_q10_I": 13.0, "psnr_q10_II": 17.6, "psnr_q10_random": 14.4, "psnr_q10_farthest": 17.9,
               "psnr_q25_II": 19.0}
    assert headline(numbers) == {"psnr_q10_rise": 4.6, "psnr_q10_lead_random": 3.2, "psnr_q10_lead_farthest": -0.3}
    assert headline({**numbers, "psnr_q10_oracle": 17.0})["psnr_q10_lead_oracle"] == 0.6
    assert headline({"psnr_q10_I": 13.0}) == {}  # no flight II yet: nothing to compare


def test_far_error_splits_a_render_s_squared_error_by_true_depth():
    truth = np.full((4, 4, 3), 0.5)
    depth = np.full((4, 4), 10.0)
    depth[0] = np.inf  # the top row is sky
    depth[1, :2] = 60.0  # and two pixels of far ground
    assert far_error(truth, truth, depth, 40.0) == (0.0, 0.375)  # an exact render: no error anywhere
    sky_wrong = truth.copy()
    sky_wrong[0] = 0.9
    assert far_error(sky_wrong, truth, depth, 40.0)[0] == pytest.approx(1.0)
    near_wrong = truth.copy()
    near_wrong[3, 3] = 0.0
    assert far_error(near_wrong, truth, depth, 40.0)[0] == 0.0
    both = sky_wrong.copy()
    both[3] = 0.1  # 4 near pixels off by 0.4, 4 sky pixels off by 0.4
    assert far_error(both, truth, depth, 40.0)[0] == pytest.approx(0.5)
    assert far_error(both, truth, depth, 5.0) == (pytest.approx(1.0), 1.0)  # every pixel is 5 m or more away
    over = truth.copy()
    over[0] = 1.7  # a render is clipped to [0, 1] as PSNR clips it
    assert far_error(over, truth, depth, 40.0)[0] == pytest.approx(1.0)
    nan = depth.copy()
    nan[2, 2] = np.nan
    assert far_error(truth, truth, nan, 40.0)[1] == pytest.approx(7 / 16)
    with pytest.raises(ValueError, match=r"\(H, W\) depth"):
        far_error(truth, truth, depth[:2], 40.0)
    with pytest.raises(ValueError, match="far_m must be positive"):
        far_error(truth, truth, depth, 0.0)


def test_the_worst_views_far_error_is_weighted_by_their_squared_error():
    rows = [{"psnr": 10.0, "far_error": 1.0, "far_pixels": 0.5},   # mse 0.1
            {"psnr": 20.0, "far_error": 0.0, "far_pixels": 0.1},   # mse 0.01
            {"psnr": 30.0, "far_error": 0.5, "far_pixels": 0.2},
            {"psnr": 40.0, "far_error": 0.5, "far_pixels": 0.2}]
    assert worst_far_error(rows, 0.25) == {"n": 1, "far_error": 1.0, "far_pixels": 0.5}
    two = worst_far_error(rows, 0.5)
    assert two["n"] == 2 and two["far_error"] == pytest.approx(0.1 / 0.11, abs=1e-4) and two["far_pixels"] == 0.3
    assert worst_far_error(rows[:1], 0.1)["n"] == 1  # at least one view
    assert worst_far_error([{"psnr": 10.0, "ssim": 0.5}]) is None  # a folder from before far_error
    assert worst_far_error([]) is None
    with pytest.raises(ValueError, match="fraction"):
        worst_far_error(rows, 0.0)


def test_the_experiment_refuses_a_far_distance_that_is_not_positive():
    from flynerf.experiments.simmission import ExperimentConfig

    with pytest.raises(ValueError, match="far_m must be a positive distance"):
        ExperimentConfig(far_m=0.0)


def test_a_flight_ended_early_is_a_warning_and_so_are_baselines_that_outnumber_flight_II():
    rec = {"flight_I": {"frames": 40, "drone_state": "waiting_plan"}, "plan": {"captures": 16},
           "baseline_random": {"extra_images": 16}, "baseline_farthest": {"extra_images": 16}}
    assert flight_warnings({**rec, "flight_II": {"frames": 16, "drone_state": "waiting_plan"}}) == []
    w = flight_warnings({**rec, "flight_II": {"frames": 8, "drone_state": "aborted", "drone_message": "waypoint [0, 4, 2]: "
                                              "not reached within 120 s (error 0.00 m)"}})
    assert w == ["flight II ended early on the drone after 8 frames: waypoint [0, 4, 2]: not reached within 120 s "
                 "(error 0.00 m)",
                 "flight II brought 8 of the plan's 16 captures; the baselines were given 16 extra images, so flight "
                 "II's leads over them are not like for like"]
    # no baselines (a real mission): only what the flights did
    assert flight_warnings({"flight_I": {"frames": 12, "drone_state": "aborted", "drone_message": "low battery"},
                            "plan": {"captures": 16}, "flight_II": {"frames": 3}}) == [
        "the survey (flight I) ended early on the drone after 12 frames: low battery",
        "flight II brought 3 of the plan's 16 captures"]
    assert flight_warnings({}) == []
