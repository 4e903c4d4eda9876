"""The report's per-altitude table and headline comparisons, on hand-made numbers."""

import pytest

from flynerf.ground.mission.report import by_altitude, headline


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
