import numpy as np
import pytest
from scipy import ndimage

from flynerf.ground.inputfilter import InputFilter, filter_frames, frame_stats


def textured(seed):
    rng = np.random.default_rng(seed)
    return (np.clip(0.5 + 0.25 * rng.standard_normal((60, 80, 3)), 0, 1) * 255).astype(np.uint8)


def test_blurred_and_badly_exposed_frames_are_rejected():
    good = [textured(i) for i in range(6)]
    blurred = ndimage.gaussian_filter(textured(9).astype(float), (3, 3, 0)).astype(np.uint8)
    dark = (textured(10) * 0.1).astype(np.uint8)
    bright = np.full((60, 80, 3), 250, np.uint8)
    keep, why = filter_frames(good + [blurred, dark, bright])
    assert keep[:6] == [True] * 6
    assert why[6:] == ["blurred", "underexposed", "overexposed"]


def test_soft_scene_is_judged_against_its_own_flight():
    soft = [ndimage.gaussian_filter(textured(i).astype(float), (2, 2, 0)).astype(np.uint8) for i in range(5)]
    assert all(filter_frames(soft)[0])
    assert frame_stats(soft[0])["sharpness"] < frame_stats(textured(0))["sharpness"]
    assert not any(filter_frames(soft, InputFilter(min_sharpness_ratio=2.0))[0])
    with pytest.raises(ValueError):
        frame_stats(np.zeros((4, 4)))


def test_a_dim_low_contrast_view_is_not_called_blurred():
    good = [textured(i) for i in range(6)]
    dim = (96 + (textured(20).astype(float) - 128) * 0.08).astype(np.uint8)  # a sharp wall in shade
    blurred = ndimage.gaussian_filter(textured(21).astype(float), (3, 3, 0)).astype(np.uint8)
    keep, why = filter_frames(good + [dim, blurred])
    assert keep[6] and why[7] == "blurred"
