"""The shipped evaluator loads (onnxruntime, no training) and scores a clean render of a scene
it never saw above degraded versions of it (blurred, floater-ridden, dark)."""

import numpy as np
from scipy import ndimage

from flynerf.ground.evaluator import Scorer, default_model_path
from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics
from flynerf.sim.world import get_scene, render


def test_shipped_model_scores_good_above_bad():
    path = default_model_path()
    assert path.stat().st_size <= 20e6
    assert (path.parent / "MODEL_CARD.md").is_file()
    scene = get_scene("courtyard")  # a sim test scene: never in the evaluator's data
    intr = Intrinsics(128, 96, 90.0, 90.0, 64.0, 48.0)
    good = render(scene, geometry.look_at_cam2world([12, -10, 7], scene.look_at), intr).rgb.astype(np.float32)
    rng = np.random.default_rng(0)
    blurred = ndimage.gaussian_filter(good, (4, 4, 0))
    blobs = ndimage.gaussian_filter(rng.random((96, 128, 1)), (6, 6, 0))
    floaters = np.clip(np.where(blobs > np.quantile(blobs, 0.6), 0.55 + 0.3 * rng.random((96, 128, 3)), good), 0, 1)
    dark = good * 0.3
    s = Scorer(path).score(np.stack([good, blurred, floaters, dark]).astype(np.float32))
    assert s[0] > max(s[1:]), s
