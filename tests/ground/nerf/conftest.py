import pytest

from flynerf.sim.blender import render_blender_dataset


@pytest.fixture(scope="session")
def tiny_blender(tmp_path_factory):
    """The totem object at 40x40: 40 training views, 6 held out."""
    out = tmp_path_factory.mktemp("totem40")
    render_blender_dataset("totem", out, size=40, n_train=40, n_val=0, n_test=6, seed=3)
    return out
