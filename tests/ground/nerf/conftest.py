import pytest

from flynerf.sim.blender import render_blender_dataset


@pytest.fixture(scope="session")
def tiny_blender(tmp_path_factory):
    """The totem object at 40x40: 40 training views, 6 held out."""
    out = tmp_path_factory.mktemp("totem40")
    render_blender_dataset("totem", out, size=40, n_train=40, n_val=0, n_test=6, seed=3)
    return out


@pytest.fixture(scope="session")
def tiny_scene(tmp_path_factory):
    """A drone scene (courtyard) in nerfstudio format at 48x36: 24 views on a sphere band."""
    import math

    from flynerf.shared.messages import Intrinsics
    from flynerf.sim.dataset import eval_sphere_poses, render_dataset
    from flynerf.sim.world import get_scene

    out = tmp_path_factory.mktemp("courtyard48")
    scene = get_scene("courtyard", 0)
    f = 0.5 * 48 / math.tan(math.radians(69.4) / 2)
    render_dataset(scene, eval_sphere_poses(scene, 24, 0), out, Intrinsics(48, 36, f, f, 24, 18))
    return out
