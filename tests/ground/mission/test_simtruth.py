import numpy as np
import pytest

from flynerf.ground.mission.simtruth import truth_quality


def test_truth_quality_meets_the_threshold_at_the_label_rules_psnr_and_rises_with_it():
    q = truth_quality([10.0, 18.0, 20.0, 22.0, 35.0, np.inf], threshold=0.7, at_db=20.0)
    assert q[2] == pytest.approx(0.7)
    assert np.all(np.diff(q) > 0) and 0.0 < q[0] < 0.02 and q[-1] == pytest.approx(1.0)
    # the filter's threshold splits the candidates where the PSNR bound does
    assert list(q < 0.7) == [True, True, False, False, False, False]
    assert truth_quality([16.0], threshold=0.5, at_db=16.0)[0] == pytest.approx(0.5)


def test_truth_quality_refuses_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        truth_quality([20.0, np.nan])
    with pytest.raises(ValueError, match="scale_db"):
        truth_quality([20.0], scale_db=0.0)
    with pytest.raises(ValueError, match="threshold"):
        truth_quality([20.0], threshold=1.0)
