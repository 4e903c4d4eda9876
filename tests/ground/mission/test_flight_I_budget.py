"""Flight I when its NeRF trained while the survey flew: its time limit, and the run the plan comes from."""

import pytest

from flynerf.ground.mission import Mission
from flynerf.ground.mission.config import MissionConfig


def test_the_time_limit_counts_from_the_survey_end_when_the_run_trained_during_it(tmp_path):
    m = Mission(tmp_path, MissionConfig(train_s_I=180.0))
    assert m._train_s_I() == 180.0
    m.records["flight_I"] = {"frames": 40, "trained_during_survey": {"steps": 665, "train_s": 102.1}}
    assert m._train_s_I() == pytest.approx(282.1)
    m.records["flight_I"]["trained_during_survey"]["resumed"] = False  # flight I's NeRF trains anew: its own limit
    assert m._train_s_I() == 180.0


def test_the_plan_comes_from_the_survey_end_snapshot_only_when_flight_I_made_one(tmp_path):
    m = Mission(tmp_path, MissionConfig())
    assert m.plan_model() == "I"  # no flight I yet, or one trained after the survey
    m.records["flight_I"] = {"frames": 40, "trained_during_survey": {"steps": 665, "train_s": 102.1}}
    assert m.plan_model() == "I"
    m.records["flight_I"]["plan_model"] = "I_plan"
    assert m.plan_model() == "I_plan"
