"""Flight I's time limit when its NeRF trained while the survey flew."""

import pytest

from flynerf.ground.mission import Mission
from flynerf.ground.mission.config import MissionConfig


def test_the_time_limit_counts_from_the_survey_end_when_the_run_trained_during_it(tmp_path):
    m = Mission(tmp_path, MissionConfig(train_s_I=180.0))
    assert m._train_s_I() == 180.0
    m.records["flight_I"] = {"frames": 40, "trained_during_survey": {"steps": 665, "train_s": 102.1}}
    assert m._train_s_I() == pytest.approx(282.1)
